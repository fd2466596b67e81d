"""Shared fixtures: the two example plants and, once per session, their certified syntheses."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # MuJoCo picks its GL backend at first import: before any test module

import signal  # noqa: E402

# A suite started as a background job of a non-interactive shell (`bash -c '... &'`, nohup) inherits
# SIGINT ignored, and so would every command a test starts: the Ctrl-C tests would then signal a
# process that cannot hear it. Ctrl-C reaches a user's command at its default disposition; give
# the suite (and through exec its children) that disposition.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import pytest  # noqa: E402

import lpvctrl  # noqa: E402
from lpvctrl.synth import synthesize  # noqa: E402


@pytest.fixture(scope="session")
def unicycle():
    return lpvctrl.load_plant("unicycle")


@pytest.fixture(scope="session")
def vtol():
    return lpvctrl.load_plant("vtol")


@pytest.fixture(scope="session")
def synth_unicycle(unicycle):
    return synthesize(unicycle, mode="vertex")


@pytest.fixture(scope="session")
def synth_vtol(vtol):
    return synthesize(vtol, mode="vertex")
