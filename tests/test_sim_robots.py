"""The robot registry: clear errors, a robot added from outside runs through every generic module
without any of them naming it, and the entry points load (``--help``) without importing MuJoCo
at ``import sim``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import lpvctrl
from sim import robots
from sim.closedloop import run_scenario, summarize
from sim.robots.unicycle import Unicycle, UnicycleOrbit

ROOT = Path(__file__).resolve().parents[1]


def test_get_lists_registered_names():
    assert {"unicycle", "vtol"} <= set(robots.names())
    assert robots.get("vtol").plant == "vtol"
    with pytest.raises(ValueError, match=r"robot: expected one of \[.*'unicycle'.*'vtol'.*\], got 'boat'"):
        robots.get("boat")


def test_register_checks_its_input(monkeypatch):
    monkeypatch.setattr(robots.base, "ROBOTS", dict(robots.ROBOTS))
    with pytest.raises(TypeError, match="Robot instance"):
        robots.register(object())

    class Nameless(robots.Robot):
        plant = "unicycle"

    with pytest.raises(ValueError, match="must set name"):
        robots.register(Nameless())

    class Clash(robots.Robot):
        name, plant, robot_file, env_file = "vtol", "vtol", "vtol/robot.xml", "vtol/airspace.xml"

    with pytest.raises(ValueError, match="already registered"):
        robots.register(Clash())


class _Twin(Unicycle):
    """A robot defined outside sim/robots: the unicycle's files under another name."""

    name = "twin"

    def scenario(self, n_agents, plant, **kw):
        return UnicycleOrbit(n_agents, robot=self, **kw)  # the unicycle's own scenario class


@pytest.fixture
def twin(monkeypatch):
    monkeypatch.setattr(robots.base, "ROBOTS", dict(robots.ROBOTS))
    return robots.register(_Twin())


def test_outside_robot_runs_through_the_generic_modules(twin, tmp_path):
    """Known answer: the same model and scenario under a new name give the unicycle's run bit
    for bit, through run_scenario, the network twin, compare and the fidelity report."""
    from sim import compare, fidelity

    ctrl = lpvctrl.published_controller("unicycle")
    a = run_scenario("twin", ctrl, 3, 1.0, rng=5, mode="exogenous", push_start=0.2)
    b = run_scenario("unicycle", ctrl, 3, 1.0, rng=5, mode="exogenous", push_start=0.2)
    assert a.robot is twin and b.robot is robots.get("unicycle") and a.scene.robot is twin
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.sigma, b.sigma)
    assert summarize(a)["peak_after_disturbance"] == summarize(b)["peak_after_disturbance"]
    plant = lpvctrl.load_plant("unicycle")
    ra = compare.compare(a, compare.network_twin(a, plant, ctrl), 0.2)
    rb = compare.compare(b, compare.network_twin(b, plant, ctrl), 0.2)
    assert ra["max_abs_difference"] == rb["max_abs_difference"]
    assert ra["switching_agreement"] == 1.0 and ra["max_abs_rho_difference"] < 1e-12
    rep = fidelity.report("twin", quick=True)
    assert rep["robot"] == "twin" and rep["summary"]["meets_target"] is True


def test_compare_of_a_result_with_itself_is_zero():
    ctrl = lpvctrl.published_controller("vtol")
    tr = run_scenario("vtol", ctrl, 2, 0.5)
    from sim.compare import compare

    rep = compare(tr, tr, after=0.0)
    assert rep["max_abs_difference"] == 0.0 and rep["switching_agreement"] == 1.0
    assert rep["max_abs_rho_difference"] == 0.0


def test_import_sim_loads_no_mujoco_and_sets_no_gl():
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    code = "import os, sys, sim; print('mujoco' in sys.modules, 'MUJOCO_GL' in os.environ)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["False", "False"]


# each python -m sim.* command's and each bench script's --help: tests/test_entry_points.py


@pytest.mark.parametrize("name", ["unicycle", "vtol"])
def test_interface_hook_maps_the_assembled_scene(name):
    """Robot.interface gives the LPV state map of an assembled scene: zero at the operating point
    (unicycle: hand points placed on their slots; VTOL: trimmed flight)."""
    import mujoco

    from sim.scenes import build_scene

    r = robots.get(name)
    scene = build_scene(r, 3)
    data = mujoco.MjData(scene.model)
    iface = r.interface(scene.model, 3)
    if name == "unicycle":
        from sim.robots.unicycle import orbit_slots

        ref, _ = orbit_slots(0.0, 3, 2.0, 0.5)
        iface.place(data, ref, np.zeros(3))
        mujoco.mj_kinematics(scene.model, data)
        x = iface.state(data, ref)
    else:
        from sim.robots.vtol import rho_to_airspeed

        U0 = float(rho_to_airspeed(0.5))
        iface.set_trim(data, U0)
        x = iface.state(data, U0)
    assert x.shape == (3, lpvctrl.load_plant(r.plant).n)
    np.testing.assert_allclose(x, 0.0, atol=1e-12)
