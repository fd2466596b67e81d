"""Shared fixtures: the two example plants and, once per session, their certified syntheses."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # MuJoCo picks its GL backend at first import: before any test module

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
