"""Physics closed loop: control period check, determinism, recovery after push and gust."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lpvctrl
from sim import closedloop
from sim.closedloop import consensus_summary, control_substeps, load_controller_for, pattern_family, run_scenario


def unicycle_orbit(ctrl, n_agents=5, seconds=12.0, **kw):
    return run_scenario("unicycle", ctrl, n_agents, seconds, **kw)


def vtol_gust(ctrl, n_agents=4, seconds=15.0, **kw):
    return run_scenario("vtol", ctrl, n_agents, seconds, **kw)


@pytest.fixture(scope="module")
def uni_ctrl():
    return lpvctrl.published_controller("unicycle")


@pytest.fixture(scope="module")
def vtol_ctrl():
    return lpvctrl.published_controller("vtol")


def test_control_period_must_be_integer_multiple():
    assert control_substeps(0.01, 0.002) == 5
    assert control_substeps(0.002, 0.002) == 1
    with pytest.raises(ValueError, match="control_dt.*integer multiple"):
        control_substeps(0.003, 0.002)
    with pytest.raises(ValueError, match="control_dt"):
        control_substeps(0.001, 0.002)
    with pytest.raises(ValueError, match="control_dt"):
        control_substeps(-1.0, 0.002)


def test_closed_loop_rejects_bad_control_period(uni_ctrl):
    with pytest.raises(ValueError, match="integer multiple"):
        unicycle_orbit(uni_ctrl, 3, 0.1, control_dt=0.005)


def test_pattern_family_any_n():
    plant = lpvctrl.load_plant("unicycle")
    np.testing.assert_array_equal(pattern_family(plant, 5), plant.patterns.matrices)
    fam = pattern_family(plant, 30)
    assert fam.shape == (2, 30, 30)
    eig = np.linalg.eigvalsh(fam)
    assert eig.min() > -1e-12 and eig.max() < 2 + 1e-12
    with pytest.raises(ValueError, match="at least 2"):
        pattern_family(plant, 1)


def test_controller_for_other_plant_is_rejected(vtol_ctrl, tmp_path):
    path = tmp_path / "vtol.json"
    vtol_ctrl.save(path)
    with pytest.raises(ValueError, match="vtol"):
        load_controller_for("unicycle", path)
    with pytest.raises(ValueError, match="does not exist"):
        load_controller_for("unicycle", tmp_path / "missing.json")
    with pytest.raises(ValueError, match="robot"):
        load_controller_for("boat", None)


def test_unicycle_formation_recovers_after_push(uni_ctrl):
    tr = unicycle_orbit(uni_ctrl, 5, 8.0, push_start=2.0)
    s = consensus_summary(tr, after=2.0)
    e = tr.consensus_error()
    assert e[0] > 0.05                     # starts off the formation
    assert s["peak_after_disturbance"] > 3 * e[int(1.9 / tr.control_dt)]  # the push is felt
    assert s["final"] < 0.2 * s["peak_after_disturbance"]              # and recovered
    assert s["final_disagreement"] < 1e-3  # common slot geometry
    assert s["switches"] >= 1
    # the delay follows tau(rho(t)) = 0.09 |cos 5t| from the buffer
    np.testing.assert_allclose(tr.tau, 0.09 * np.abs(np.cos(5 * tr.t)), atol=1e-12)
    assert np.abs(tr.rho[:, :, 0]).max() <= 5.0 + 1e-9  # omega saturated to the box (measured yaw rate)


def test_same_seed_same_run(uni_ctrl):
    a = unicycle_orbit(uni_ctrl, 4, 1.0, rng=7)
    b = unicycle_orbit(uni_ctrl, 4, 1.0, rng=7)
    c = unicycle_orbit(uni_ctrl, 4, 1.0, rng=8)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.sigma, b.sigma)
    assert not np.array_equal(a.x, c.x)


def test_unicycle_exogenous_mode_runs(uni_ctrl):
    tr = unicycle_orbit(uni_ctrl, 5, 3.0, mode="exogenous", push_start=10.0)
    np.testing.assert_allclose(tr.rho[:, 0, 0], 5 * np.sin(tr.t), atol=1e-12)
    e = tr.consensus_error()
    assert e[-1] < 0.3 * e[0]


def test_thirty_unicycles_same_controller(uni_ctrl):
    tr = unicycle_orbit(uni_ctrl, 30, 5.0, push_start=1.0)
    s = consensus_summary(tr, after=1.0)
    assert s["final"] < 0.25 * s["peak_after_disturbance"]


def test_vtol_returns_to_trim_after_gust(vtol_ctrl):
    tr = vtol_gust(vtol_ctrl, 4, 16.0)
    s = consensus_summary(tr, after=1.0)
    assert s["initial"] == 0.0
    assert s["peak_after_disturbance"] > 0.5
    assert s["final"] < 0.25 * s["peak_after_disturbance"]
    np.testing.assert_allclose(tr.tau, 0.25 + 0.2 * tr.rho[:, :, 0].mean(axis=1), atol=1e-12)
    rho = tr.rho[:, :, 0]  # each agent's measured airspeed parameter
    assert 0.6 < rho.min() < rho.max() < 0.8


def test_closedloop_cli(tmp_path, capsys):
    out = tmp_path / "s.json"
    assert closedloop.main(["unicycle", "--published", "--agents", "3", "--seconds", "1", "--out", str(out)]) == 0
    summ = json.loads(out.read_text())
    assert summ["n_agents"] == 3 and len(summ["series"]["t"]) >= 10
    with pytest.raises(SystemExit):
        closedloop.main(["unicycle", "--agents", "1"])


@pytest.mark.parametrize("robot,seconds,tol", [("unicycle", 6.0, 0.15), ("vtol", 6.0, 0.15)])
def test_physics_matches_network_simulation(robot, seconds, tol):
    """The same scenario through MuJoCo and through lpvctrl's network DDE simulation: the
    consensus errors agree to within the servo lag (unicycle) / the rotor lag and the airspeed
    scheduling (VTOL: its rig's rotors lag 0.08 s, which the paper's plant lacks; 0.097 measured,
    0.014 with the ideal rotor, tests/test_vtol_rotor.py)."""
    from sim.compare import run_comparison

    rep = run_comparison(robot, seconds=seconds)
    assert rep["max_difference_relative_to_peak"] < tol
    assert rep["physics"]["peak_after_disturbance"] == pytest.approx(
        rep["network_peak_after_disturbance"], rel=0.1)
