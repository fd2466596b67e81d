"""The diffdrive's physics against its network twin (issue 19, item 3): the wheeled rig realises
the slot-frame plant ``diffdrive_physical`` (hand velocity lagging its command by the wheel
servos' 15 ms, world frame), so the MuJoCo run and the LPV DDE of the same loop agree.

What had made them differ (measured): the servos lag (v, omega) in the body frame, not the world
frame (a rotation term omega R J b, 7.5 mm/s of command at the orbit), the proportional servos
droop under the yaw moment of the centripetal force about the centre of mass, the tyres creep
sideways under that force, and the wheels roll on less than their radius. Each is a closed form
or a measurement of the rig, checked here against the physics."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import lpvctrl
from sim.robots import diffdrive as dd
from sim.robots import get
from helpers import zero_controller


def _steady_hand_velocity(rig, setpoints, seconds=1.2, average=0.3):
    """Mean body-frame hand velocity (v, v_lat + d omega) and yaw rate of the rig's robot with its
    wheel setpoints held at ``setpoints`` (2,) after rolling steadily at them."""
    iface, m, d = rig.iface, rig.model, rig.data
    rig.start((0.0, 0.0))
    w = np.asarray(setpoints, float)
    v0, om0 = iface.r_roll * (w[0] + w[1]) / 2, iface.r_roll * (w[1] - w[0]) / iface.b
    iface.set_rolling(d, [[v0, om0]])
    d.ctrl[iface.act_left[0]], d.ctrl[iface.act_right[0]] = w
    acc = np.zeros(3)
    n = int(round(average / rig.h))
    steps = int(round(seconds / rig.h))
    for k in range(steps):
        mujoco.mj_step(m, d)
        if k >= steps - n:
            acc += iface.body_velocity(d)[0]
    v, lat, om = acc / n
    return np.array([v, lat + iface.d * om]), om


@pytest.mark.parametrize("u", [(1.0, 0.5), (0.5, 1.0), (1.0, -0.5), (0.8, 0.0)])
def test_interface_realises_the_commanded_hand_velocity(u):
    """Steady rolling under the interface's setpoints for u = (v, omega): the hand's body-frame
    velocity is (v, d omega) within 0.3 mm/s. The plain map (v -+ omega b / 2) / r misses it by
    the rolling radius (0.3 %) and, turning, by the side creep and the servo droop (> 3 mm/s)."""
    rig = dd._Rig()
    iface = rig.iface
    iface.compensate_creep = True  # as in the slot-frame scenario (DiffDriveOrbit, frame "slot")
    want = np.array([u[0], iface.d * u[1]])
    got, _ = _steady_hand_velocity(rig, iface.wheel_setpoints(rig.data, [u])[0])
    assert np.max(np.abs(got - want)) < 3e-4, (got, want)
    plain = [(u[0] - u[1] * iface.b / 2) / iface.r, (u[0] + u[1] * iface.b / 2) / iface.r]
    raw, _ = _steady_hand_velocity(rig, plain)
    assert np.max(np.abs(raw - want)) > (3e-3 if u[1] else 1e-3)


def test_rolling_radius_and_load_droop_closed_forms():
    """r_roll = r - (r - z_rest) / 2 (the contact point midway through the static penetration):
    straight, the wheels at w give v = w r_roll within 0.01 %. Turning at (v, omega) = (1, 0.5)
    with the plain setpoints, the yaw rate exceeds its setpoint by k_w v omega (the servos'
    droop under the centripetal force's moment about the centre of mass) within 10 %."""
    rig = dd._Rig()
    iface = rig.iface
    assert iface.r_roll == pytest.approx(iface.r - (iface.r - dd.rest_height()) / 2)
    got, _ = _steady_hand_velocity(rig, [20.0, 20.0])
    assert got[0] == pytest.approx(20.0 * iface.r_roll, rel=1e-4)
    v, om = 1.0, 0.5
    _, om_a = _steady_hand_velocity(rig, [(v - om * iface.b / 2) / iface.r_roll, (v + om * iface.b / 2) / iface.r_roll])
    k_w = 2 * iface.r_roll ** 2 * (-iface.x_com) * iface.mass / (iface.b ** 2 * iface.kv)
    assert om_a - om == pytest.approx(k_w * v * om, rel=0.1)
    assert iface.x_com < 0  # behind the axle: the centripetal force turns the robot further


@pytest.mark.parametrize("kind", ["forward", "turn"])
def test_rig_servo_matches_the_plant_files_lag(kind):
    """A small wheel-servo step on the floor (forward: both wheels; turn: opposite): the body's
    63 % time equals the lag the plant file diffdrive_physical models, within two physics steps."""
    from sim.robots.unicycle import plant_lag

    rig = dd._Rig()
    st = dd.step_response(rig, kind, 1.0, v0=0.5)
    assert not st["saturated"]
    T = plant_lag(lpvctrl.load_plant(get("diffdrive").physical_plant))
    assert T == pytest.approx(0.015)
    assert abs(st["body_t63_s"] - T) <= 2 * rig.h, st



def _open_loop_difference(seconds=3.0, **kw):
    from sim.closedloop import run_scenario
    from sim.compare import compare, network_twin

    plant = lpvctrl.load_plant(get("diffdrive").physical_plant)
    ctrl = zero_controller(plant)
    traj = run_scenario("diffdrive", ctrl, 2, seconds, plant=plant, push_force=(0.0, 0.0), **kw)
    return compare(traj, network_twin(traj, plant, ctrl))


def test_open_loop_rig_follows_the_plant(monkeypatch):
    """With u = 0 (no feedback to hide a bias) 2 robots follow their slots on the feedforward
    alone: physics and network twin (the plant's own x' = Omega J x + nu, nu lagging) stay
    within 5 % of the peak over 3 s (measured 0.6 %). Without the lag's rotation term in the
    command (the servos lag in the body frame) the robots drift off at the 7.5 mm/s it is worth:
    > 50 % (measured 92 %)."""
    rep = _open_loop_difference()
    assert rep["max_difference_relative_to_peak"] < 0.05, rep["max_difference_relative_to_peak"]
    monkeypatch.setattr(dd.DiffDriveOrbit, "lag_frame_correction", lambda self, data: np.zeros((self.n, 2)))
    assert _open_loop_difference()["max_difference_relative_to_peak"] > 0.5


@pytest.mark.slow
def test_physical_controller_twin_within_15_percent():
    """`python -m sim.compare diffdrive --controller <its physical controller>` (the default
    10 s, 5 robots, push at 4 s): physics and twin within 15 % of the peak. Slow: from an empty
    synthesis cache the held-loop controller takes minutes to solve."""
    from sim.closedloop import physical_controller
    from sim.compare import compare, network_twin
    from sim.closedloop import run_scenario

    ctrl, plant = physical_controller("diffdrive")
    r = get("diffdrive")
    traj = run_scenario(r, ctrl, 5, r.default("compare_seconds"), rng=0, plant=plant)
    rep = compare(traj, network_twin(traj, plant, ctrl), r.disturbance_start(traj.events))
    assert rep["max_difference_relative_to_peak"] <= 0.15


def test_the_push_counts_as_the_twins_w_in_the_lag_check(monkeypatch):
    """The one-period lag check (not_covered.hand_velocity_model_error) takes an 8 N side push as the
    network twin does (push_w: held by the servos and tyres), not as the unicycle's free push
    T F / m: over a run with the push (u = 0, 3 robots) the error stays below 5 mm/s; counted as
    T F / m it reads over 15 mm/s, an accounting error, not the rig's."""
    from sim.closedloop import simulate
    from sim.exchange import default_exchange
    from sim.robots.unicycle import HandPointOrbit

    plant = lpvctrl.load_plant(get("diffdrive").physical_plant)
    ctrl = zero_controller(plant)

    def err():
        agents = get("diffdrive").scenario(3, plant, push_start=0.3, push_force=(8.0, 0.0))
        tr = simulate(agents, ctrl, plant, 0.8, exchange=default_exchange(0))
        return tr.not_covered["hand_velocity_model_error"]["largest_error_m_s"]

    assert err() < 5e-3
    monkeypatch.setattr(dd.DiffDriveOrbit, "push_lag_target", HandPointOrbit.push_lag_target)
    assert err() > 15e-3


def test_tyre_friction_axis_sets_the_tyres_only():
    """The scenario's tyre_friction sets the sliding friction of every robot's two tyres (which
    win the contact by priority) and nothing else; a bad value is a one-line error naming it."""
    plant = lpvctrl.load_plant(get("diffdrive").physical_plant)
    slippery = get("diffdrive").scenario(2, plant, tyre_friction=0.05).model
    default = get("diffdrive").scenario(2, plant).model
    tyre = np.array([slippery.geom(g).name.endswith(("/tyre_left", "/tyre_right")) for g in range(slippery.ngeom)])
    assert tyre.sum() == 4
    np.testing.assert_array_equal(slippery.geom_friction[tyre, 0], 0.05)
    np.testing.assert_array_equal(default.geom_friction[tyre, 0], 1.0)
    np.testing.assert_array_equal(slippery.geom_friction[~tyre], default.geom_friction[~tyre])
    np.testing.assert_array_equal(slippery.geom_friction[tyre, 1:], default.geom_friction[tyre, 1:])
    with pytest.raises(ValueError, match="tyre_friction"):
        get("diffdrive").scenario(2, plant, tyre_friction=-1.0)


@pytest.mark.slow
def test_slippery_floor_leaves_the_envelope():
    """DiffDrive.more_stress["slip"] (tyre friction 0.05, no push): the tyres cannot hold the orbit's
    centripetal force, the robots skid and the run (5 robots, 12 s) leaves its envelope, late
    (the envelope sees the skid only through the torque the servos then demand), while the same
    controller on the default floor stays inside. Slow: the held-loop controller, 24 s of physics."""
    from sim.closedloop import physical_controller, run_scenario

    ctrl, plant = physical_controller("diffdrive")
    r = get("diffdrive")
    n, secs = r.default("agents"), r.default("seconds")
    slip = run_scenario(r, ctrl, n, secs, rng=0, plant=plant, **r.more_stress["slip"])
    assert not slip.envelope["inside"] and "actuator_demand" in slip.envelope["left"]
    # the lag model's one-period error shows the skid from its onset (nominal: 3 mm/s)
    assert slip.not_covered["hand_velocity_model_error"]["largest_error_m_s"] > 0.1
    dry = run_scenario(r, ctrl, n, secs, rng=0, plant=plant, push_force=(0.0, 0.0))
    assert dry.envelope["inside"]
    assert dry.not_covered["hand_velocity_model_error"]["largest_error_m_s"] < 0.01


def test_hand_velocity_from_qvel_equals_the_point_jacobian():
    """The slot-frame scenario's hand velocity from qvel (the axle's velocity plus R (omega x s))
    against MuJoCo's point Jacobian at the hand (mj_jac at p_axle + d R e_x, times qvel), for a
    formation in random poses and velocities."""
    plant = lpvctrl.load_plant("diffdrive_physical")
    sc = get("diffdrive").scenario(3, plant)
    m = sc.model
    data = mujoco.MjData(m)
    rng = np.random.default_rng(4)
    sc.reset(data, rng)
    data.qvel[:] = rng.uniform(-1.5, 1.5, m.nv)
    mujoco.mj_forward(m, data)
    got = sc._hand_velocity_now(data)
    jacp = np.zeros((3, m.nv))
    want = np.zeros((3, 2))
    for i in range(3):
        b = m.body(f"agent{i}/base").id
        p = data.xpos[b] + sc.iface.d * data.xmat[b].reshape(3, 3)[:, 0]
        mujoco.mj_jac(m, data, jacp, None, p, b)
        want[i] = (jacp @ data.qvel)[:2]
    assert np.max(np.abs(want)) > 0.5
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
