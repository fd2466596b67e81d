"""The physics loop's per-tick update is one array operation over the agents: it must equal the
per-agent reference it replaced (a loop over agents for the controllers, one mj_objectVelocity
per hand site, one mj_step per physics substep), on a small case: 3 physical unicycles (slot
frame, servo lag), the sampled exchange, a push that starts and ends inside control periods."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import lpvctrl
from lpvctrl.model.controller import Controller
from sim.envelope import coverage_of
from sim.exchange import default_exchange
from sim.loop import PhysicsLoop, simulate
from sim.robots.unicycle import UnicycleOrbit, plant_lag

N, SECONDS = 3, 0.2
PUSH = {"push_start": 0.053, "push_duration": 0.1, "push_force": (20.0, 40.0)}  # inside periods 5 and 15


@pytest.fixture(scope="module")
def plant():
    return lpvctrl.load_plant("unicycle_physical")


@pytest.fixture(scope="module")
def ctrl(plant):
    """A hand-made controller of the physical plant (no synthesis): gains that move with Omega, so
    the gains are evaluated per agent; a stable Ma."""
    rng = np.random.default_rng(3)
    n, nu, ny = plant.n, plant.nu, plant.ny
    g = {"Ma": -2.0 * np.eye(n)[None].repeat(2, 0) + 0.1 * rng.standard_normal((2, n, n)),
         "Mb": 0.2 * rng.standard_normal((2, n, n)), "Ba": 0.3 * rng.standard_normal((2, n, ny)),
         "Ca": 0.5 * rng.standard_normal((2, nu, n)), "Cb": 0.2 * rng.standard_normal((2, nu, n)),
         "Da": -0.5 * rng.standard_normal((2, nu, ny))}
    return Controller(plant.name, tuple(plant.params), plant.box.lower, plant.box.upper, g)


def _orbit(plant, cls=UnicycleOrbit):
    return cls(N, frame="slot", omega_limit=None, lag=plant_lag(plant), **PUSH)


class PerAgent(UnicycleOrbit):
    """The reference: one mj_objectVelocity per hand site, one mj_step per substep."""

    def hand_velocity(self, data):
        out = np.empty((self.n, 2))
        res = np.zeros(6)
        for i, sid in enumerate(self.iface.site_hand):
            mujoco.mj_objectVelocity(self.model, data, mujoco.mjtObj.mjOBJ_SITE, int(sid), res, 0)
            out[i] = res[3:5]
        return out

    def substep_runs(self, t, h, k):
        return None


def _rk4(Ma, x, f, h):
    def rhs(z):
        return Ma @ z + f
    k1 = rhs(x)
    k2 = rhs(x + 0.5 * h * k1)
    k3 = rhs(x + 0.5 * h * k2)
    k4 = rhs(x + h * k3)
    return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def _reference(plant, ctrl, cov):
    """The closed loop with a Python loop over agents: each agent's gains at its own rho, its
    neighbour sum term by term, its own RK4."""
    loop = PhysicsLoop(_orbit(plant, PerAgent), plant, SECONDS, ctrl.n, ctrl.nu, rng=0,
                       exchange=default_exchange(0), coverage=cov)
    xk = np.zeros((N, ctrl.n))
    for s in range(loop.steps + 1):
        tick = loop.sense(xk)
        u, xn = np.zeros((N, ctrl.nu)), np.zeros_like(xk)
        for i in range(N):
            g = ctrl.at(tick.signals.controller[i])
            nb = sum(tick.pattern[i, j] * tick.received[j] for j in range(N))
            u[i] = g["Ca"] @ xk[i] + g["Cb"] @ nb + g["Da"] @ tick.y[i]
            xn[i] = _rk4(g["Ma"], xk[i], g["Mb"] @ nb + g["Ba"] @ tick.y[i], loop.control_dt)
        loop.act(u)
        xk = xn
    return loop.trajectory()


def test_vectorised_tick_equals_the_per_agent_reference(plant, ctrl):
    cov = coverage_of(ctrl, plant)
    fast = simulate(_orbit(plant), ctrl, plant, SECONDS, rng=0, exchange=default_exchange(0), coverage=cov)
    ref = _reference(plant, ctrl, cov)
    assert fast.t.size == ref.t.size == 21
    assert np.max(np.abs(ref.u)) > 0.05 and np.max(np.abs(ref.x)) > 0.01  # a loop that does something
    # the per-agent products sum in another order than einsum's: equal to round-off
    for name in ("x", "u", "qpos", "positions", "rho", "age", "tau"):
        a, b = getattr(fast, name), getattr(ref, name)
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-13, err_msg=name)
    assert np.array_equal(fast.sigma, ref.sigma)
    assert np.array_equal(fast.envelope_series["violations"], ref.envelope_series["violations"])
    # the lag model's check (the vectorised hand velocities feed it)
    e_f = fast.not_covered["hand_velocity_model_error"]["largest_error_m_s"]
    e_r = ref.not_covered["hand_velocity_model_error"]["largest_error_m_s"]
    assert e_r > 0 and abs(e_f - e_r) <= 1e-12 * max(1.0, e_r)


def test_hand_velocity_equals_mj_object_velocity(plant):
    """All sites in one array operation equal MuJoCo's per-site mj_objectVelocity (a moving,
    turning formation; agreement to the last bits or round-off)."""
    fast, ref = _orbit(plant), _orbit(plant, PerAgent)
    data = mujoco.MjData(fast.model)
    fast.reset(data, np.random.default_rng(1))
    data.ctrl[:] = np.random.default_rng(2).uniform(-2, 2, data.ctrl.size)
    mujoco.mj_step(fast.model, data, nstep=7)
    v_ref = PerAgent.hand_velocity(ref, data)
    assert np.max(np.abs(v_ref)) > 0.1
    np.testing.assert_allclose(fast.hand_velocity(data), v_ref, rtol=1e-14, atol=1e-15)


def test_substep_runs_step_the_same_physics(plant):
    """mj_step(nstep) over the runs in which the push is constant = one mj_step per substep,
    bit for bit, across the push's start and end inside control periods (body frame: the servo
    setpoints held over the control period); with the servos in the plant (slot frame, lag) the
    setpoints change at every physics step, so nothing is grouped."""
    assert _orbit(plant).substep_runs(0.05, 0.002, 5) is None
    paper = lpvctrl.load_plant("unicycle")  # the body-frame model (rho1, rho2; n = 2)
    a, b = (cls(N, frame="body", omega_limit=None, **PUSH) for cls in (UnicycleOrbit, PerAgent))
    qs = []
    for ag in (a, b):
        cov = {"box": {"names": ["rho1", "rho2"], "lower": [-5.0, 0.0], "upper": [5.0, 1.0]}, "rate": [5.0, 5.0],
               "tau_bar": 0.09, "delay_rate": "inf", "lam_range": [0.0, 2.0]}
        loop = PhysicsLoop(ag, paper, SECONDS, 2, 2, rng=0, exchange=default_exchange(0), coverage=cov)
        rows = []
        for s in range(loop.steps + 1):
            loop.sense(np.zeros((N, 2)))
            loop.act(np.full((N, 2), 0.3))
            rows.append(loop.data.qpos.copy())
        qs.append(np.array(rows))
    assert a.substep_runs(0.05, 0.002, 5) == [2, 3]  # the push starts at 0.053 s: after two substeps
    assert np.max(np.abs(qs[0][-1] - qs[0][0])) > 0.01
    assert np.array_equal(qs[0], qs[1])


def test_the_1000_agent_family_is_inside_the_certified_lambda_range(plant):
    """What makes the certificate hold for 1000 unicycles: the runs' pattern family for N = 1000
    (sim.loop.pattern_family: the circulants with sigma = 1, 2) has its eigenvalues, closed form
    and numerically, in the physical plant's certified lambda range; and the loop's sparse
    neighbour sums (from 64 agents on) equal the dense product to round-off."""
    import scipy.sparse

    from lpvctrl.model.patterns import circulant_eigenvalues
    from sim.loop import SPARSE_PATTERNS_FROM, pattern_family

    fam = pattern_family(plant, 1000)
    assert fam.shape == (2, 1000, 1000)
    lo, hi = plant.lam_range
    for sigma, P in enumerate(fam, start=1):
        eig = np.linalg.eigvalsh(P)
        closed = np.sort(circulant_eigenvalues(1000, sigma))
        np.testing.assert_allclose(eig, closed, atol=1e-12)
        assert lo - 1e-12 <= eig.min() and eig.max() <= hi + 1e-12
        assert np.count_nonzero(P[0]) == 2 * sigma + 1
    assert SPARSE_PATTERNS_FROM <= 1000
    x = np.random.default_rng(0).standard_normal((1000, 4))
    np.testing.assert_allclose(scipy.sparse.csr_array(fam[1]) @ x, fam[1] @ x, rtol=0, atol=1e-14)


def _servo_reference(ag, data, t):
    """The per-step servo law agent by agent, written as MATH §7.1's rig states it (world-frame
    target S = R(psi) diag(1, d) u + r' - T Omega^2 r at the step's lag-weighted mean time,
    v = e(phi) . S + T d <omega^2>, omega = n(phi) . S / d at the heading's mean), with
    orbit_slots and slot_frame: (N, 3) setpoints (x, y, yaw)."""
    from sim.robots.unicycle import orbit_slots, slot_frame

    h, T, d = ag.model.opt.timestep, ag.lag, ag.iface.d
    a = np.exp(-h / T)
    tw = h / (1 - a) - T
    m1, relax = h * a / (T * (1 - a)), T * (1 - np.exp(-tw / T))
    r, rdot = orbit_slots(t + tw, ag.n, ag.radius, ag.omega)
    psi = slot_frame(t + tw, ag.n, ag.omega)
    out = np.zeros((ag.n, 3))
    for i in range(ag.n):
        c, s = np.cos(psi[i]), np.sin(psi[i])
        S = np.array([[c, -s], [s, c]]) @ (np.array([1.0, d]) * ag._u_held[i]) + rdot[i] - T * ag.omega ** 2 * r[i]
        om0, heading = data.qvel[ag.iface.dof_phi[i]], data.qpos[ag.iface.qpos_phi[i]]
        phi = heading + tw * om0
        for _ in range(2):
            w = (-np.sin(phi) * S[0] + np.cos(phi) * S[1]) / d
            phi = heading + w * tw + (om0 - w) * relax
        e, nrm = np.array([np.cos(phi), np.sin(phi)]), np.array([-np.sin(phi), np.cos(phi)])
        w = nrm @ S / d
        om2 = w * w + 2 * w * (om0 - w) * m1 + (om0 - w) ** 2 * a
        v = e @ S + T * d * om2
        out[i] = [v * e[0], v * e[1], w]
    return out


def test_per_step_servo_law_equals_the_per_agent_formula(plant):
    """The servo setpoints written at each physics step (one pass over the agents, in the slot's
    angle and the heading's offset from it) equal the law computed agent by agent in the world
    frame, at random poses, velocities, inputs and times; and the demand is the largest
    |setpoint| / range."""
    ag = _orbit(plant)
    data = mujoco.MjData(ag.model)
    rng = np.random.default_rng(5)
    i = ag.iface
    for _ in range(5):
        data.qpos[:] = rng.uniform(-3, 3, ag.model.nq)
        data.qvel[:] = rng.uniform(-8, 8, ag.model.nv)
        t = float(rng.uniform(0, 10))
        ag.actuate(data, t, rng.uniform(-4, 4, (N, 2)))
        ref = _servo_reference(ag, data, t)
        got = np.stack([data.ctrl[i.act_x], data.ctrl[i.act_y], data.ctrl[i.act_phi]], axis=1)
        assert np.max(np.abs(ref)) > 1.0
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
        rngs = ag.model.actuator_ctrlrange[np.stack([i.act_x, i.act_y, i.act_phi], axis=1), 1]
        assert ag.demand() >= np.max(np.abs(ref) / rngs) - 1e-12


def test_skipped_stages_change_no_bit_of_the_physics(plant):
    """The unicycle scene skips what computes zeros for it (sensors, contacts, constraints, springs,
    dampers, gravity, whose generalized force vanishes with slides across it and hinges along it):
    the same qpos and qvel, bit for bit, as with every stage on; a tilted hinge keeps gravity."""
    from sim.robots.unicycle import _gravity_does_no_work

    ag = _orbit(plant)
    m = ag.model
    D = mujoco.mjtDisableBit
    for bit in (D.mjDSBL_GRAVITY, D.mjDSBL_SPRING, D.mjDSBL_DAMPER, D.mjDSBL_CONTACT):
        assert m.opt.disableflags & int(bit)
    rng = np.random.default_rng(7)
    q0, v0, c = rng.uniform(-2, 2, m.nq), rng.uniform(-3, 3, m.nv), rng.uniform(-5, 5, m.nu)
    out = []
    for flags in (m.opt.disableflags, 0):
        m.opt.disableflags = flags
        data = mujoco.MjData(m)
        data.qpos[:], data.qvel[:], data.ctrl[:] = q0, v0, c
        mujoco.mj_step(m, data, nstep=20)
        out.append((data.qpos.copy(), data.qvel.copy()))
    assert np.max(np.abs(out[0][0] - q0)) > 0.01
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])
    m.jnt_axis[m.joint("agent0/yaw").id] = (0.0, 0.6, 0.8)  # agent 0's yaw hinge tilted: gravity works
    assert not _gravity_does_no_work(m)


def test_measured_hand_velocity_is_that_of_the_state_reached(plant, ctrl):
    """Every tick's measured slot-frame hand velocity (x[:, 2:4]) is the velocity of the state the
    physics reached, as a fresh mj_forward and mj_objectVelocity of a copy of it give, not that of
    the integrator's last RK4 stage (what MuJoCo's derived quantities hold after mj_step, about
    1e-3 m/s off: read before the forward and kept for the next tick, it was the measured x in 3
    ticks of 4)."""
    import copy

    from sim.robots.unicycle import orbit_slots, slot_frame

    ag = _orbit(plant)
    ref = _orbit(plant, PerAgent)
    loop = PhysicsLoop(ag, plant, SECONDS, ctrl.n, ctrl.nu, rng=0, exchange=default_exchange(0),
                       coverage=coverage_of(ctrl, plant))
    worst = 0.0
    for s in range(loop.steps + 1):
        tick = loop.sense(np.zeros((N, ctrl.n)))
        d2 = _forwarded(ag.model, copy.copy(loop.data))
        _, rdot = orbit_slots(tick.t, N, ag.radius, ag.omega)
        psi = slot_frame(tick.t, N, ag.omega)
        v = PerAgent.hand_velocity(ref, d2) - rdot
        nu = np.stack([np.cos(psi) * v[:, 0] + np.sin(psi) * v[:, 1], -np.sin(psi) * v[:, 0] + np.cos(psi) * v[:, 1]], 1)
        worst = max(worst, float(np.max(np.abs(tick.x[:, 2:4] - nu))))
        loop.act(np.full((N, ctrl.nu), 0.5) * np.sin(s))  # a moving input: the servos in their transients
    assert worst < 1e-12, worst
    # and the stale stage is far from it (what the check guards against): one step without the forward
    d3 = copy.copy(loop.data)
    ag.actuate(d3, float(loop.out_t[-1]), np.full((N, ctrl.nu), 2.0))
    mujoco.mj_step(ag.model, d3)
    before = PerAgent.hand_velocity(ref, d3)
    assert np.max(np.abs(before - PerAgent.hand_velocity(ref, _forwarded(ag.model, d3)))) > 1e-5


def _forwarded(model, data):
    mujoco.mj_forward(model, data)
    return data


def test_the_derived_quantities_read_are_mj_forwards_bit_for_bit(plant):
    """After mj_step the scenario brings up to date only what it reads (sim.robots.unicycle._derived:
    kinematics, centres of mass, body velocities): the same numbers as a full mj_forward."""
    import copy

    from sim.robots.unicycle import _derived

    ag = _orbit(plant)
    data = mujoco.MjData(ag.model)
    rng = np.random.default_rng(11)
    data.qpos[:], data.qvel[:] = rng.uniform(-3, 3, ag.model.nq), rng.uniform(-5, 5, ag.model.nv)
    data.ctrl[:] = rng.uniform(-5, 5, ag.model.nu)
    mujoco.mj_step(ag.model, data, nstep=3)
    a, b = copy.copy(data), copy.copy(data)
    _derived(ag.model, a)
    mujoco.mj_forward(ag.model, b)
    assert not np.array_equal(data.site_xpos, b.site_xpos)  # mj_step left them a stage old
    for name in ("site_xpos", "xpos", "xmat", "subtree_com", "cvel", "cdof"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
