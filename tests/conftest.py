"""Shared fixtures: the two example plants and, once per session, their certified syntheses."""

import pytest

import lpvctrl
from lpvctrl.synth import synthesize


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
