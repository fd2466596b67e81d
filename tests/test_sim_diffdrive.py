"""The differential drive's robot module (sim/robots/diffdrive.py): its LPV interface against
MuJoCo's own kinematics and sensors, the wheel-speed map, the push-as-disturbance map against
the physics, the servo lag against J_eff / kv, the fidelity report and a short closed loop."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim.closedloop import load_controller_for, run_scenario
from sim.robots import diffdrive as dd
from sim.robots import get


@pytest.fixture()
def rig():
    return dd._Rig()


def test_registered_with_the_unicycle_plant():
    r = get("diffdrive")
    assert r.plant == "unicycle"
    assert r.robot_file == "diffdrive/robot.xml"


def test_state_heading_and_yaw_rate_match_mujoco(rig):
    """x = R(phi)^T (p_hand - ref) from qpos equals the same map on MuJoCo's site position and
    body frame; the yaw rate equals the gyro's z reading (the robot upright)."""
    iface, m, d = rig.iface, rig.model, rig.data
    rng = np.random.default_rng(0)
    for _ in range(5):
        rig.start(rng.uniform(-0.5, 0.5, 2))
        iface.apply(d, rng.uniform([-1, -3], [1, 3])[None, :])
        for _ in range(50):
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
        ref = rng.uniform(-2, 2, (1, 2))
        R = d.xmat[iface.body[0]].reshape(3, 3)
        phi = np.arctan2(R[1, 0], R[0, 0])
        assert iface.heading(d)[0] == pytest.approx(phi, abs=1e-12)
        p = d.site_xpos[iface.site_hand[0], :2] - ref[0]
        expect = [np.cos(phi) * p[0] + np.sin(phi) * p[1], -np.sin(phi) * p[0] + np.cos(phi) * p[1]]
        np.testing.assert_allclose(iface.state(d, ref)[0], expect, atol=1e-12)
        gyro = d.sensordata[m.sensor("agent0/gyro").adr[0]:][:3]
        assert iface.yaw_rate(d)[0] == pytest.approx((R @ gyro)[2], abs=1e-9)


def test_wheel_setpoints(rig):
    """(v -+ omega b / 2) / r_roll where no load acts (straight); turning
    while rolling, the yaw setpoint carries the creep and droop compensation (its steady answer
    against the physics: tests/test_diffdrive_twin.py)."""
    iface, d = rig.iface, rig.data
    r, b = iface.r_roll, iface.b
    assert (iface.r, b) == (0.05, pytest.approx(0.17))
    sp = iface.wheel_setpoints(d, [[0.8, 0.0]])
    np.testing.assert_allclose(sp, [[0.8 / r, 0.8 / r]])
    v, om = iface.load_compensation(0.8, iface.creep_compensation(0.8, 2.0))
    np.testing.assert_allclose(iface.wheel_setpoints(d, [[0.8, 2.0]]), [[(v - om * b / 2) / r, (v + om * b / 2) / r]])
    limited = dd.DiffDriveInterface(rig.model, 1, omega_limit=1.0)
    v, om = limited.load_compensation(0.0, 1.0)  # the yaw rate clipped to 1 first
    np.testing.assert_allclose(limited.wheel_setpoints(d, [[0.0, 3.0]]), [[(v - b / 2) / r, (v + b / 2) / r]])
    with pytest.raises(ValueError, match="mode"):
        dd.DiffDriveInterface(rig.model, 1, mode="exogenous")


def _push_response(rig, force, seconds=0.3):
    """Robot rolling at 1 m/s heading +x; mean (v, yaw rate) change over the last half of a push."""
    iface, m, d = rig.iface, rig.model, rig.data
    rig.start((1.0, 0.0))
    iface.apply(d, [[1.0, 0.0]])
    for _ in range(100):
        mujoco.mj_step(m, d)
    base = iface.body_velocity(d)[0]
    n = int(round(seconds / rig.h))
    acc = []
    for k in range(n):
        d.xfrc_applied[iface.body[0], :2] = force
        mujoco.mj_step(m, d)
        if k >= n // 2:
            acc.append(iface.body_velocity(d)[0] - base)
    return np.mean(acc, axis=0)


@pytest.mark.parametrize("force", [(4.0, 0.0), (-6.0, 0.0), (0.0, 5.0), (0.0, -8.0)])
def test_push_map_matches_the_physics(rig, force):
    """A push below the skid threshold changes (v, yaw rate) by push_w's w = (F_long r^2 / (2 kv),
    2 r^2 x_c F_lat / (b^2 kv)) (quasi-static: the servo time constant, 15 ms, is short against
    the 0.15 s averaged); the side slip stays below 1 cm/s."""
    dv, dlat, dyaw = _push_response(rig, force)
    m = rig.model
    i = rig.iface
    x_c = float(m.body("agent0/base").ipos[0])
    w1 = force[0] * i.r ** 2 / (2 * i.kv)
    w2 = 2 * i.r ** 2 * x_c * force[1] / (i.b ** 2 * i.kv)
    if force[0]:
        assert dv == pytest.approx(w1, rel=0.1)
    else:
        assert dyaw == pytest.approx(w2, rel=0.1)
    assert abs(dlat) < 0.01


def test_servo_lag_matches_inertia_over_kv(rig):
    """Small forward step (unsaturated): the body's 63 % time is J_eff / kv (J_eff = J_wheel +
    armature + M r^2 / 2), within two physics steps (the sampling)."""
    st = dd.step_response(rig, "forward", 1.0, v0=0.5)
    assert not st["saturated"]
    tau = dd.servo_time_constant_theory(rig)
    assert abs(st["body_t63_s"] - tau) <= 2 * rig.h
    assert st["body_final"] == pytest.approx(st["body_final_ideal"], rel=5e-3)
    big = dd.step_response(rig, "forward", 20.0)
    assert big["saturated"] and big["body_t63_s"] > 3 * tau  # the torque limit, not kv, sets it


def test_fidelity_report_quick():
    import lpvctrl

    rep = dd.fidelity_report(lpvctrl.load_plant("unicycle"), quick=True)
    s = rep["summary"]
    assert s["meets_target"]
    inside = [r for r in rep["trajectory"] if r["amplitude"] <= 1.0]
    outside = [r for r in rep["trajectory"] if r["amplitude"] > 3.0]
    assert all(r["max_motor_torque_fraction"] < 1.0 for r in inside)
    # beyond the motors' limits the LPV model stops describing the robot
    assert all(r["max_motor_torque_fraction"] >= 1.0 - 1e-9 and r["rel_error_quasi_lpv"] > 0.5 for r in outside)
    row0 = next(r for r in rep["linearisation"] if r["rho1"] == 0.0)
    assert row0["A_rel"] < 1e-9 and row0["B_eff"][0][0] == pytest.approx(1.0, abs=5e-3)


def test_orbit_closed_loop_converges():
    """5 robots with the published unicycle gains: the formation error falls from its initial
    value to a small residual (the servos' droop under tyre scrub, which a static gain leaves)."""
    ctrl, plant = load_controller_for("diffdrive", None)
    traj = run_scenario("diffdrive", ctrl, 5, 6.0, plant=plant)
    e = traj.consensus_error()
    assert e[0] > 0.05
    assert e[-1] < 0.01
    assert traj.envelope["quantities"]["rho[rho1]"]["fraction_inside"] == 1.0  # yaw rate inside [-5, 5]


def test_interface_hook_on_an_assembled_scene():
    """Robot.interface maps an assembled 3-agent scene: hand points placed on their orbit slots
    give x = 0, and they stand upright at rest height."""
    from sim.robots.unicycle import orbit_slots
    from sim.scenes import build_scene

    scene = build_scene(get("diffdrive"), 3)
    data = mujoco.MjData(scene.model)
    iface = get("diffdrive").interface(scene.model, 3)
    ref, rdot = orbit_slots(0.0, 3, 2.0, 0.5)
    iface.place(data, ref, np.arctan2(rdot[:, 1], rdot[:, 0]))
    mujoco.mj_forward(scene.model, data)
    np.testing.assert_allclose(iface.state(data, ref), 0.0, atol=1e-12)
    np.testing.assert_allclose(data.site_xpos[iface.site_hand, :2], ref, atol=1e-12)
    np.testing.assert_allclose(data.qpos[iface.qpos_root + 2], dd.rest_height())
