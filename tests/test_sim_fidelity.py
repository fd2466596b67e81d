"""The LPV interface maps against the MuJoCo linearisation (known answers: MATH §7.1, §7.2)."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from sim import fidelity, lpvfit
from sim.robots import unicycle as U
from sim.robots import vtol as V
from sim.robots.unicycle import UnicycleInterface, orbit_slots
from sim.robots.vtol import S_DIAG, VtolInterface, airspeed_to_rho, rho_to_airspeed
from sim.robots import get
from sim.scenes import build_scene


def test_airspeed_schedule_round_trip():
    # 135 kn is rho = 0.6825 (MATH §6.3); 60 kn is rho = 0
    assert airspeed_to_rho(135 * 0.514444) == pytest.approx(0.6825, abs=1e-6)
    assert rho_to_airspeed(0.0) == pytest.approx(60 * 0.514444)
    assert airspeed_to_rho(rho_to_airspeed(0.37)) == pytest.approx(0.37)


@pytest.mark.parametrize("rho", [0.0, 0.6825, 1.0])
def test_vtol_linearisation_equals_lpv(vtol, rho):
    """Central differences of MuJoCo's dynamics, after S, equal A(rho), B(rho): the force split
    of §7.2 reproduces every entry, including the kinematic U0 theta and the -g' theta terms."""
    A, B = V.linearise(vtol, rho)
    np.testing.assert_allclose(A, vtol.part("A_a1", [rho]), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(B, vtol.part("B_a2", [rho]), rtol=1e-6, atol=1e-7)


def test_vtol_transition_linearisation(vtol):
    """One RK4 step with forces in mjcb_control, logm / h: A, B to O(h^4) (well under 1e-3)."""
    A, B = V.linearise_transition(vtol, 0.4)
    assert lpvfit.rel(A, vtol.part("A_a1", [0.4])) < 1e-5
    assert lpvfit.rel(B, vtol.part("B_a2", [0.4])) < 1e-5
    assert mujoco.get_mjcb_control() is None  # the callback is removed afterwards


def test_vtol_emulation_mode_linearisation(vtol):
    A, B = V.linearise(vtol, 0.2, mode="emulation")
    np.testing.assert_allclose(A, vtol.part("A_a1", [0.2]), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(B, vtol.part("B_a2", [0.2]), rtol=1e-6, atol=1e-7)


def test_vtol_linearisation_detects_missing_thrust_tilt(vtol, monkeypatch):
    """The check can fail: without the thrust tilting with the body, a14 loses -g'."""
    orig = VtolInterface.forces

    def no_tilt(self, data, rho, U0, u, **kw):
        f = orig(self, data, rho, U0, u, **kw)
        th = data.qpos[self.qpos_th]
        f[:, 0] += self.mass * self.g * np.sin(th)   # undo the thrust x-component -m g sin(theta)
        return f

    monkeypatch.setattr(VtolInterface, "forces", no_tilt)
    A, _ = V.linearise(vtol, 0.6825)
    ref = vtol.part("A_a1", [0.6825])
    g_deg = 9.80665 * 3.28084 / 57.2958  # g' = 0.5615 (ft/s^2 per degree)
    assert A[0, 3] - ref[0, 3] == pytest.approx(g_deg, rel=1e-4)


def test_vtol_trim_is_equilibrium_and_state_map(vtol):
    scene = build_scene(get("vtol"), 3)
    data = mujoco.MjData(scene.model)
    iface = VtolInterface(scene.model, vtol, 3)
    U0 = rho_to_airspeed(0.5)
    iface.set_trim(data, U0)
    mujoco.mj_forward(scene.model, data)
    np.testing.assert_allclose(iface.state(data, U0), 0.0, atol=1e-12)
    iface.apply(data, 0.5, U0, np.zeros((3, 2)))
    mujoco.mj_forward(scene.model, data)
    np.testing.assert_allclose(data.qacc, 0.0, atol=1e-9)
    assert iface.rho(data) == pytest.approx([0.5] * 3)
    # units: 1 m/s climb is x2 = -3.28084 ft/s, 1 deg pitch is x4 = 1
    data.qvel[iface.dof_z[1]] = 1.0
    data.qpos[iface.qpos_th[2]] = np.deg2rad(1.0)
    x = iface.state(data, U0)
    assert x[1, 1] == pytest.approx(-S_DIAG[1])
    assert x[2, 3] == pytest.approx(1.0)


def test_vtol_w4_rejected(vtol):
    scene = build_scene(get("vtol"), 2)
    data = mujoco.MjData(scene.model)
    iface = VtolInterface(scene.model, vtol, 2)
    w = np.zeros((2, 5))
    w[0, 3] = 1.0
    with pytest.raises(ValueError, match="w4"):
        iface.forces(data, 0.5, 40.0, np.zeros((2, 2)), w=w)


def test_vtol_small_input_trajectory_matches(vtol):
    rows = V.trajectory_errors(vtol, [1e-3, 1.0], seconds=0.5)
    assert rows[0]["rel_error"] < 1e-4          # linear regime: integration error only
    assert rows[1]["rel_error"] > 10 * rows[0]["rel_error"]  # nonlinearity grows with amplitude


@pytest.mark.parametrize("rho1", [-5.0, -1.3, 0.0, 2.0, 5.0])
def test_unicycle_hand_point_linearisation_exact(unicycle, rho1):
    A, B = U.linearise(unicycle, rho1)
    np.testing.assert_allclose(A, unicycle.part("A_a1", [rho1, 0.0]), atol=1e-9)
    np.testing.assert_allclose(B, unicycle.part("B_a2", [rho1, 0.0]), atol=1e-9)


def test_unicycle_model_exact_away_from_operating_point(unicycle):
    """x' = A(omega) x + B u holds for any state and input (no linearisation)."""
    assert U.exactness(unicycle, n_samples=15, rng=3) < 1e-9


def test_unicycle_state_map_and_feedforward():
    scene = build_scene(get("unicycle"), 4)
    m = scene.model
    d = mujoco.MjData(m)
    iface = UnicycleInterface(m, 4)
    r, rdot = orbit_slots(0.0, 4, 2.0, 0.5)
    phi = np.arctan2(rdot[:, 1], rdot[:, 0])   # tangent headings
    iface.place(d, r, phi)
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(iface.state(d, r), 0.0, atol=1e-12)
    # the orbit centre is at body-frame (0, -r) for a tangent, counter-clockwise agent
    np.testing.assert_allclose(iface.state(d), [[0.0, -2.0]] * 4, atol=1e-12)
    uff = iface.feedforward(d, rdot)
    np.testing.assert_allclose(uff, [[1.0, 0.0]] * 4, atol=1e-12)  # v = r Omega, omega = 0 at the slot


def test_unicycle_exogenous_mode_follows_lpv(unicycle):
    """Mode (b): with phi' = rho1(t) exogenous, x obeys the LPV model up to the servo lag."""
    scene = build_scene(get("unicycle"), 1)
    m = scene.model
    d = mujoco.MjData(m)
    iface = UnicycleInterface(m, 1, mode="exogenous")
    h = m.opt.timestep
    x_lpv = np.array([0.0, 0.0])
    mujoco.mj_forward(m, d)
    x_lpv = iface.state(d)[0]
    u = np.array([[0.3, -1.0]])
    for k in range(500):
        rho1 = 5 * np.sin(k * h)
        iface.apply(d, u, rho1_exo=rho1)
        mujoco.mj_step(m, d)
        A = unicycle.part("A_a1", [rho1, 0.0])
        x_lpv = x_lpv + h * (A @ x_lpv + unicycle.part("B_a2", [rho1, 0.0]) @ u[0])
    x = iface.state(d)[0]
    assert np.linalg.norm(x - x_lpv) < 0.02 * np.linalg.norm(x_lpv)


def test_fidelity_cli_writes_json_and_plot(tmp_path):
    out = tmp_path / "f.json"
    png = tmp_path / "f.png"
    assert fidelity.main(["unicycle", "--out", str(out), "--plot", str(png), "--quick"]) == 0
    rep = json.loads(out.read_text())
    assert rep["summary"]["meets_target"] is True
    assert png.stat().st_size > 1000
    assert not list(tmp_path.glob(".*tmp"))


def test_rotation_zoh_step_matches_expm():
    import scipy.linalg

    A = np.array([[0.0, 2.5], [-2.5, 0.0]])
    B = np.diag([1.0, 0.1])
    x, u, h = np.array([0.3, -0.2]), np.array([0.5, 1.5]), 0.01
    M = np.zeros((4, 4))
    M[:2, :2], M[:2, 2:] = A * h, B * h
    E = scipy.linalg.expm(M)
    np.testing.assert_allclose(U.rotation_zoh_step(A, B, x, u, h), E[:2, :2] @ x + E[:2, 2:] @ u,
                               atol=1e-14)
    np.testing.assert_allclose(U.rotation_zoh_step(0 * A, B, x, u, h), x + h * B @ u, atol=1e-15)
