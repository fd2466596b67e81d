"""The unicycle robot (MATH §7.1): LPV interface, orbit scenario, fidelity rig, camera and the
push-as-disturbance map, registered as ``"unicycle"`` (model ``models/unicycle/``, plant
``unicycle``).

LPV state: the hand point p_h (site ``hand``, d = 0.1 m ahead of the axle) resolved in the body
frame, relative to a reference r_i(t) (the obstacle centre, or agent i's slot on the orbit):
    x_i = R(phi_i)^T (p_h,i - r_i(t))                                     (N, 2), metres
It obeys x_i' = [[0, w_i], [-w_i, 0]] x_i + diag(1, d) [v_i; w_i] - R^T r_i'(t) exactly.

Two modes on the same model (three velocity servos per agent):
- ``"physical"`` (realization a, quasi-LPV): u = (v, omega) -> servo setpoints
  (v cos phi, v sin phi, omega); rho1 = the measured yaw rate, monitored against |rho1| <= 5 and
  |rho1'| <= 5 (and omega optionally saturated to the box).
- ``"exogenous"`` (realization b, paper-faithful): the heading follows phi_ref' = rho1(t) given
  from outside (the paper's schedule ``lpvctrl.signals.paper_unicycle``), and the slides move the
  hand point holonomically with body-frame velocity diag(1, d) u, so x obeys the LPV model
  exactly with rho1 exogenous.
rho2 = |cos 5t| is artificial (it only schedules the delay) and always exogenous.

Reusable by other hand-point robots (e.g. a wheeled differential drive on the same plant):
:func:`orbit_slots`, :func:`hand_state`, :func:`hand_feedforward`, :class:`HandPointOrbit`
(the orbit scenario, given an interface factory), :func:`push_w`, :func:`orbit_camera`,
:func:`hand_point_plot` and ``SchedulingMonitor`` (from :mod:`sim.loop`).
"""

from __future__ import annotations

import cmath
import functools
import math

import mujoco
import numpy as np

import lpvctrl

from ..loop import Agents, SchedulingMonitor, Signals
from ..lpvfit import input_sequence, lpv_zoh_sim, rel, central_jacobian
from ..scenes import build_scene
from .base import Robot, register

__all__ = [
    "NAME", "HAND_OFFSET", "orbit_slots", "slot_frame", "hand_state", "hand_feedforward", "SchedulingMonitor",
    "UnicycleInterface", "HandPointOrbit", "UnicycleOrbit", "push_w", "orbit_camera",
    "linearise", "exactness", "table", "rotation_zoh_step", "trajectory_errors", "hand_point_plot",
    "Unicycle", "ROBOT",
]

NAME = "unicycle"

#: d, the hand point's distance ahead of the axle (m); B = diag(1, d) in the plant
HAND_OFFSET = 0.1


def orbit_slots(t: float, n_agents: int, radius: float, omega: float, centre=(0.0, 0.0)):
    """Slots on a circle about ``centre``: positions r (N, 2) and velocities r' (N, 2) at time t.

    Slot i sits at angle omega t + 2 pi i / N (counter-clockwise for omega > 0).
    """
    ang = omega * t + 2 * np.pi * np.arange(n_agents) / n_agents
    c, s = np.cos(ang), np.sin(ang)
    r = np.asarray(centre, dtype=float)[None, :] + radius * np.stack([c, s], axis=1)
    rdot = radius * omega * np.stack([-s, c], axis=1)
    return r, rdot


def slot_frame(t: float, n_agents: int, omega: float) -> np.ndarray:
    """psi_i(t) (N,): the angle of agent i's slot frame, which turns with the orbit at omega
    (x axis along the slot's direction of travel for omega > 0)."""
    return omega * t + 2 * np.pi * np.arange(n_agents) / n_agents + np.pi / 2


def _as_slice(idx: np.ndarray):
    """``idx`` (K,) as an equivalent slice when it is an increasing arithmetic progression, else itself."""
    idx = np.asarray(idx)
    if idx.ndim != 1 or idx.size < 2:
        return idx
    step = int(idx[1] - idx[0])
    if step < 1 or not np.array_equal(np.diff(idx), np.full(idx.size - 1, step)):
        return idx
    return slice(int(idx[0]), int(idx[-1]) + 1, step)


def _cols(*cols) -> np.ndarray:
    """(N, k) from k columns (N,): ``np.stack(cols, axis=1)`` without its per-call overhead (the
    physics loop calls this every tick)."""
    out = np.empty((len(cols[0]), len(cols)))
    for j, c in enumerate(cols):
        out[:, j] = c
    return out


def _rotT(phi: np.ndarray, vec: np.ndarray, cs=None) -> np.ndarray:
    """R(phi)^T vec for phi (N,), vec (N, 2); cs: (cos phi, sin phi) when already known."""
    c, s = (np.cos(phi), np.sin(phi)) if cs is None else cs
    v0, v1 = vec[:, 0], vec[:, 1]
    return _cols(c * v0 + s * v1, -s * v0 + c * v1)


def _rot(phi: np.ndarray, vec: np.ndarray, cs=None) -> np.ndarray:
    c, s = (np.cos(phi), np.sin(phi)) if cs is None else cs
    v0, v1 = vec[:, 0], vec[:, 1]
    return _cols(c * v0 - s * v1, s * v0 + c * v1)


def hand_state(phi, hand_xy, ref=None) -> np.ndarray:
    """The hand-point LPV state x = R(phi)^T (p_h - ref): phi (N,), hand_xy (N, 2), ref (N, 2)."""
    p = np.asarray(hand_xy, dtype=float)
    if ref is not None:
        p = p - np.asarray(ref, dtype=float)
    return _rotT(np.asarray(phi, dtype=float), p)


def hand_feedforward(phi, ref_dot, d: float = HAND_OFFSET) -> np.ndarray:
    """u_ff (N, 2) with diag(1, d) u_ff = R(phi)^T r'(t): cancels a moving reference exactly."""
    b = _rotT(np.asarray(phi, dtype=float), np.asarray(ref_dot, dtype=float))
    b[:, 1] /= d
    return b


class UnicycleInterface:
    """The LPV interface of ``n_agents`` unicycles in one MuJoCo model.

    model: scene with agent i's joints ``agent{i}/slide_x``, ``slide_y``, ``yaw``, actuators
    ``servo_x``, ``servo_y``, ``servo_yaw`` and site ``hand``; mode: ``"physical"`` or
    ``"exogenous"``; omega_limit: saturate the commanded yaw rate to +-omega_limit in the
    physical mode (None: no saturation, only monitoring).
    """

    nx, nu, ny, nw = 2, 2, 2, 2

    def __init__(self, model: mujoco.MjModel, n_agents: int, mode: str = "physical",
                 d: float = HAND_OFFSET, omega_limit: float | None = 5.0,
                 prefixes: list[str] | None = None):
        if mode not in ("physical", "exogenous"):
            raise ValueError(f"mode: expected 'physical' or 'exogenous', got {mode!r}")
        self.model = model
        self.mode = mode
        self.d = float(d)
        self.omega_limit = omega_limit
        self.n_agents = int(n_agents)
        prefixes = prefixes if prefixes is not None else [f"agent{i}/" for i in range(self.n_agents)]
        if len(prefixes) != self.n_agents:
            raise ValueError(f"prefixes: expected {self.n_agents}, got {len(prefixes)}")
        self.qpos_x = np.array([model.joint(p + "slide_x").qposadr[0] for p in prefixes])
        self.qpos_y = np.array([model.joint(p + "slide_y").qposadr[0] for p in prefixes])
        self.qpos_phi = np.array([model.joint(p + "yaw").qposadr[0] for p in prefixes])
        self.dof_x = np.array([model.joint(p + "slide_x").dofadr[0] for p in prefixes])
        self.dof_y = np.array([model.joint(p + "slide_y").dofadr[0] for p in prefixes])
        self.dof_phi = np.array([model.joint(p + "yaw").dofadr[0] for p in prefixes])
        self.act_x = np.array([model.actuator(p + "servo_x").id for p in prefixes])
        self.act_y = np.array([model.actuator(p + "servo_y").id for p in prefixes])
        self.act_phi = np.array([model.actuator(p + "servo_yaw").id for p in prefixes])
        self.site_hand = np.array([model.site(p + "hand").id for p in prefixes])
        self.body = np.array([model.body(p + "base").id for p in prefixes])
        # the same indices as slices where they are evenly spaced (agents compiled in order): a
        # slice is a view, read and written without numpy's fancy-indexing cost, every tick
        self._sl = {k: _as_slice(getattr(self, k)) for k in ("qpos_x", "qpos_y", "qpos_phi", "dof_phi",
                                                               "act_x", "act_y", "act_phi")}
        offs = np.array([model.site_pos[s][0] for s in self.site_hand])
        if not np.allclose(offs, self.d):
            raise ValueError(f"model: the hand site must be d = {self.d} m ahead of the axle, got {offs}")

    # ---------------------------------------------------------------- state
    def heading(self, data: mujoco.MjData) -> np.ndarray:
        """phi (N,), rad."""
        return data.qpos[self._sl["qpos_phi"]].copy()

    def hand(self, data: mujoco.MjData) -> np.ndarray:
        """Hand-point positions p_h (N, 2), world frame (needs mj_kinematics/mj_forward/mj_step)."""
        return data.site_xpos[self.site_hand, :2].copy()

    def state(self, data: mujoco.MjData, ref=None) -> np.ndarray:
        """LPV state x = R(phi)^T (p_h - ref): (N, 2); ref (N, 2) or None (the origin)."""
        return hand_state(self.heading(data), self.hand(data), ref)

    def yaw_rate(self, data: mujoco.MjData) -> np.ndarray:
        """Measured yaw rate (N,), rad/s: the scheduling parameter rho1 in the physical mode."""
        return data.qvel[self._sl["dof_phi"]].copy()

    def feedforward(self, data: mujoco.MjData, ref_dot) -> np.ndarray:
        """u_ff (N, 2) with diag(1, d) u_ff = R(phi)^T r'(t): cancels the moving slot exactly."""
        return hand_feedforward(self.heading(data), ref_dot, self.d)

    def place(self, data: mujoco.MjData, hand_xy, phi) -> None:
        """Set the pose so that the hand points are at hand_xy (N, 2) with headings phi (N,)."""
        phi = np.broadcast_to(np.asarray(phi, dtype=float), (self.n_agents,))
        hand_xy = np.asarray(hand_xy, dtype=float)
        data.qpos[self.qpos_x] = hand_xy[:, 0] - self.d * np.cos(phi)
        data.qpos[self.qpos_y] = hand_xy[:, 1] - self.d * np.sin(phi)
        data.qpos[self.qpos_phi] = phi

    # ---------------------------------------------------------------- inputs
    def servo_setpoints(self, data: mujoco.MjData, u, w=None, rho1_exo=None) -> np.ndarray:
        """Servo setpoints (N, 3) = (xdot, ydot, phidot) for inputs u (N, 2) (+ w (N, 2)).

        physical: (v cos phi, v sin phi, omega), omega saturated to +-omega_limit if set;
        exogenous: phidot = rho1_exo (N,) and the hand point moves with R(phi) diag(1, d)(u + w).
        """
        u = np.asarray(u, dtype=float).reshape(self.n_agents, 2)
        if w is not None:
            u = u + np.asarray(w, dtype=float).reshape(self.n_agents, 2)
        phi = self.heading(data)
        if self.mode == "physical":
            v, om = u[:, 0], u[:, 1]
            if self.omega_limit is not None:
                om = np.clip(om, -self.omega_limit, self.omega_limit)
            return _cols(v * np.cos(phi), v * np.sin(phi), om)
        if rho1_exo is None:
            raise ValueError("rho1_exo: the exogenous mode needs the prescribed yaw rate rho1(t)")
        om = np.broadcast_to(np.asarray(rho1_exo, dtype=float), (self.n_agents,))
        hand_vel = _rot(phi, np.stack([u[:, 0], self.d * u[:, 1]], axis=1))
        # axle velocity = hand velocity - d omega (-sin phi, cos phi)
        px = hand_vel[:, 0] + self.d * om * np.sin(phi)
        py = hand_vel[:, 1] - self.d * om * np.cos(phi)
        return np.stack([px, py, om], axis=1)

    def apply(self, data: mujoco.MjData, u, w=None, rho1_exo=None) -> np.ndarray:
        """Write the servo setpoints of :meth:`servo_setpoints` into data.ctrl; returns them (N, 3)."""
        sp = self.servo_setpoints(data, u, w=w, rho1_exo=rho1_exo)
        sl = self._sl
        data.ctrl[sl["act_x"]] = sp[:, 0]
        data.ctrl[sl["act_y"]] = sp[:, 1]
        data.ctrl[sl["act_phi"]] = sp[:, 2]
        return sp

    def set_velocity(self, data: mujoco.MjData, setpoints) -> None:
        """Write setpoints (N, 3) straight into qvel (the ideal-servo limit)."""
        sp = np.asarray(setpoints, dtype=float)
        data.qvel[self.dof_x] = sp[:, 0]
        data.qvel[self.dof_y] = sp[:, 1]
        data.qvel[self.dof_phi] = sp[:, 2]


# ===================================================================== scenario
class HandPointOrbit(Agents):
    """N hand-point robots orbiting the obstacle (MATH §7.1): slots on a circle of radius
    ``radius`` turning at ``omega``; LPV state = slot error in the body frame; feedforward cancels
    the slot motion; rho1 = measured yaw rate (``mode="physical"``) or 5 sin t (``"exogenous"``,
    the paper's schedule), rho2 = |cos 5t|; agent ``push_agent`` is pushed by a world force
    ``push_force`` (N) during [push_start, push_start + push_duration). omega_limit saturates and
    omega_rate_limit (rad/s^2) rate-limits the commanded yaw rate, keeping rho1 inside the design
    box and rate bound by construction (MATH §7.1 a); None: only monitored.

    frame: ``"body"`` (the paper's model: x in the body frame, rho1 = each agent's measured yaw
    rate, rho2 = |cos 5t|; the first-round controllers) or ``"slot"`` (the physical plant
    ``unicycle_physical``: x_i = R(psi_i)^T (p_h,i - r_i) in the slot frame, which turns at the
    orbit rate Omega for every agent, so x_i' = Omega J x_i + diag(1, d) u_i exactly, u_i being
    the hand point's velocity in the slot frame; plants and controllers all run on rho = Omega,
    the formation's common scheduling signal; the yaw rate is then not a scheduling parameter).

    A robot reuses this by passing ``robot`` (its ``Robot``; default the unicycle) and ``interface(model, n, mode,
    omega_limit)`` returning an object with ``state(data, ref)``, ``feedforward(data, ref_dot)``,
    ``yaw_rate(data)``, ``place(data, hand_xy, phi)``, ``apply(data, u, rho1_exo=None)``,
    ``body`` (N,) body ids for the push, ``site_hand`` (N,) site ids and ``omega_limit``.
    """

    nu = ny = 2

    def __init__(self, n_agents: int, radius: float | None = None, speed: float = 1.0,
                 mode: str = "physical", init_error: float = 0.15, push_agent: int = 0,
                 push_start: float = 4.0, push_duration: float = 0.3,
                 push_force=(0.0, 60.0), omega_limit: float | None = 5.0,
                 omega_rate_limit: float | None = None, frame: str = "body", *, robot=None,
                 interface=None, lag: float | None = None, heading_error: float = 0.2):
        if frame not in ("body", "slot"):
            raise ValueError(f"frame: expected 'body' or 'slot', got {frame!r}")
        if frame == "slot" and mode != "physical":
            raise ValueError(f"frame: the slot frame needs mode 'physical', got mode {mode!r}")
        if lag is not None and (frame != "slot" or not (np.isfinite(lag) and lag > 0)):
            raise ValueError(f"lag: expected a time constant > 0 (s) with the slot frame, got {lag!r} ({frame} frame)")
        self.frame = frame
        #: the actuator time constant the plant models (None: the plant takes the commanded hand
        #: velocity as the actual one): the LPV state is then [slot error; slot-frame hand velocity]
        self.lag = None if lag is None else float(lag)
        if self.lag is not None:
            self.ny = 4
        self._nu_err = 0.0
        self._nu_max = 0.0
        self._pending = None
        self.robot = ROBOT if robot is None else robot
        self.n = int(n_agents)
        self.radius = float(radius) if radius is not None else max(2.0, 0.45 * self.n / (2 * np.pi))
        self.omega = speed / self.radius
        self.scene = build_scene(self.robot, self.n)
        self.model = self.scene.model
        make = interface or (lambda model, n, mode, omega_limit: UnicycleInterface(
            model, n, mode=mode, omega_limit=omega_limit))
        self.iface = make(self.model, self.n, mode, omega_limit)
        self.mode = mode
        self.schedule = lpvctrl.signals.paper_unicycle()
        self.init_error = init_error
        #: the start's heading spread about the slot's tangent, rad (uniform in +-heading_error)
        self.heading_error = float(heading_error)
        self.push_agent = push_agent
        self.push = (push_start, push_start + push_duration)
        self.push_force = np.asarray(push_force, dtype=float)
        self.push_body = self.iface.body[push_agent] if push_agent is not None else None
        self.monitor = None  # the loop's envelope monitor watches every run (sim.envelope)
        self.omega_rate_limit = omega_rate_limit
        self._last_omega = None
        self._t_last = None
        self._om_cmd = None
        self._lag = 0.0
        self._om_cmd_max = 0.0
        self._yaw_rate_max = 0.0
        self._slot_cache = self._nu_cache = self._slot_base = self._hv_idx = None

    def events(self) -> dict:
        return {"push_agent": self.push_agent, "push_window": list(self.push),
                "push_force_N": self.push_force.tolist(), "orbit_radius": self.radius,
                "orbit_rate": self.omega, "mode": self.mode,
                "omega_limit": self.iface.omega_limit, "omega_rate_limit": self.omega_rate_limit,
                "frame": self.frame}

    def reset(self, data, rng):
        r, rdot = orbit_slots(0.0, self.n, self.radius, self.omega)
        phi = np.arctan2(rdot[:, 1], rdot[:, 0]) + rng.uniform(-self.heading_error, self.heading_error, self.n)
        err = rng.uniform(-self.init_error, self.init_error, (self.n, 2))
        self.iface.place(data, r + err, phi)
        mujoco.mj_forward(self.model, data)
        self._last_omega = None
        self._om_cmd = None
        self._lag = self._om_cmd_max = self._yaw_rate_max = 0.0
        self._slot_cache = self._nu_cache = None
        # an episode's own measurements (a scenario reset for another episode starts from none)
        self._nu_err = self._nu_max = 0.0
        self._pending = None
        self._u_held, self._servo_t = None, None
        self._sub_demand = self._last_sub_demand = 0.0

    def _rho1(self, data, t):
        if self.mode == "exogenous":
            return np.full(self.n, self.schedule.rho(t)[0])
        return self.iface.yaw_rate(data)

    def actuator_time_constant(self) -> float:
        """The slowest of this rig's velocity servos, M_jj / kv over the actuated joints (the joint
        inertia at the reference pose over the servo gain): what the plant's lag must cover."""
        m = self.model
        out = 0.0
        for a in range(m.nu):
            kv = -float(m.actuator_biasprm[a, 2])
            if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or kv <= 0:
                continue
            dof = int(m.jnt_dofadr[m.actuator_trnid[a, 0]])
            out = max(out, float(m.dof_M0[dof]) / kv)
        return out

    def push_lag_target(self, data, t0: float) -> np.ndarray:
        """(2,) the push as the disturbance w, not model error: it enters like u, a force F on a
        servo-held body of mass m moving the lag's target by T F / m (slot frame, at t0)."""
        acc = self.push_force / float(self.model.body_subtreemass[self.push_body])
        psi = slot_frame(t0, self.n, self.omega)
        return self.lag * _rotT(psi[[self.push_agent]], acc[None])[0]

    def lag_frame_correction(self, data) -> np.ndarray:
        """World vector (N, 2) added to the commanded hand velocity so that the rig's servos realise
        the plant's lag of the world-frame hand velocity (zero here: the robot's servos lag in the
        world frame, or the remainder is left as model error)."""
        return np.zeros((self.n, 2))

    def hand_velocity(self, data) -> np.ndarray:
        """World velocity (N, 2) of each hand site: MuJoCo's ``mj_objectVelocity`` (world frame)
        for all sites in one array operation, the same arithmetic: the body's com-based spatial
        velocity cvel = [omega; v] moved to the site, v - (p_site - c_root) x omega."""
        if self._hv_idx is None:  # the sites' bodies and their roots (fixed for the model)
            sid = self.iface.site_hand
            body = self.model.site_bodyid[sid]
            self._hv_idx = (sid, body, self.model.body_rootid[body])
        sid, body, root = self._hv_idx
        cvel = data.cvel[body]
        dif = data.site_xpos[sid] - data.subtree_com[root]
        out = np.empty((self.n, 2))
        out[:, 0] = cvel[:, 3] - (dif[:, 1] * cvel[:, 2] - dif[:, 2] * cvel[:, 1])
        out[:, 1] = cvel[:, 4] - (dif[:, 2] * cvel[:, 0] - dif[:, 0] * cvel[:, 2])
        return out

    def _slots(self, t):
        """(r, r', psi, (cos psi, sin psi)) of the slots at t: :func:`orbit_slots` and :func:`slot_frame`, computed
        once per control tick (measure, actuate and after_control ask at the same instants);
        the arrays are shared: read only."""
        c = self._slot_cache
        if c is None or c[0] != t:
            # orbit_slots and slot_frame's arithmetic, their t-independent parts kept
            if self._slot_base is None:
                self._slot_base = 2 * np.pi * np.arange(self.n) / self.n
            ang = self.omega * t + self._slot_base
            cs, sn = np.cos(ang), np.sin(ang)
            r = _cols(0.0 + self.radius * cs, 0.0 + self.radius * sn)
            ro = self.radius * self.omega
            psi = ang + np.pi / 2
            c = self._slot_cache = (t, r, _cols(ro * -sn, ro * cs), psi, (np.cos(psi), np.sin(psi)))
        return c[1], c[2], c[3], c[4]

    def _slot_velocity(self, data, t) -> np.ndarray:
        """nu_i = R(psi_i)^T (p_h,i' - r_i'(t)): the hand's velocity relative to its slot, slot frame
        (kept while neither t nor the physics moves: after_control at t and the next tick's
        measure and actuate at t read the same state; read only)."""
        key = (t, float(data.time), id(data))
        c = self._nu_cache
        if c is None or c[0] != key:
            _, rdot, psi, cs = self._slots(t)
            c = self._nu_cache = (key, _rotT(psi, self.hand_velocity(data) - rdot, cs))
        return c[1]

    def measure(self, data, t):
        r, _, psi, cs = self._slots(t)
        if self.frame == "slot":
            x = _rotT(psi, self.iface.hand(data) - r, cs)
            if self.lag is not None:
                x = np.concatenate([x, self._slot_velocity(data, t)], axis=1)
        else:
            x = self.iface.state(data, r)
        return x, x.copy()

    def signals(self, data, t) -> Signals:
        """slot frame: rho = Omega for every plant and controller (common, exact). body frame:
        each plant's rho1 is its measured yaw rate, its controller's the same clipped to the box,
        against the common rho_bar = (Omega, |cos 5t|) (the formation's nominal yaw rate)."""
        if self.frame == "slot":
            om = np.full((self.n, 1), self.omega)
            return Signals(om, om.copy(), np.array([self.omega]), np.array([self.omega]))
        rho, rho_delay = self.scheduling(data, t)
        plant = rho.copy()
        plant[:, 0] = self._rho1(data, t)
        common = np.array([self.omega if self.mode == "physical" else float(plant[0, 0]), float(rho[0, 1])])
        return Signals(plant, rho, common, rho_delay)

    def demand(self) -> float:
        """|commanded yaw rate| / omega_limit of the last command (> 1: saturated, outside the model)."""
        return getattr(self, "_demand", 0.0)

    def uncovered(self) -> dict:
        if self.lag is not None:  # the plant models the servos: what is left is the lag model's error
            return {"hand_velocity_model_error": {
                "what": f"the hand's slot-frame velocity one control period ahead against the plant's first-order "
                        f"actuator model (time constant {self.lag:g} s), the push counted as w: model error (covered "
                        "only by a certificate with a model-error channel, in a run inside its region)",
                "largest_error_m_s": self._nu_err, "largest_velocity_m_s": self._nu_max}}
        return {"yaw_servo_lag": {
            "what": "the velocity servos (time constant mass/kv = 0.01 s) lag their setpoints; the LPV model "
                    "takes the commanded velocities as the actual ones",
            "largest_yaw_rate_tracking_error_rad_s": self._lag,
            "largest_commanded_yaw_rate_rad_s": self._om_cmd_max,
            "largest_measured_yaw_rate_rad_s": self._yaw_rate_max}}

    def scheduling(self, data, t):
        rho1 = self._rho1(data, t)
        rho2 = float(self.schedule.rho(t)[1])
        rho = _cols(np.clip(rho1, -5.0, 5.0), np.full(self.n, rho2))
        return rho, np.array([0.0, rho2])

    def actuate(self, data, t, u):
        r, rdot, psi, cs = self._slots(t)
        if self.frame == "slot":
            # hand velocity = R(psi) diag(1, d) u + r'(t); (v, omega) = diag(1, 1/d) R(phi)^T of it
            d = getattr(self.iface, "d", HAND_OFFSET)
            ff = rdot
            if self.lag is not None:
                # the servos lag their setpoints: command r' + T r'' so that the slot's own motion is
                # followed exactly (r'' = -Omega^2 (r - c)); u is then the lag's input in the slot frame
                ff = rdot - self.lag * self.omega ** 2 * r + self.lag_frame_correction(data)
                self._pending = (t, self._slot_velocity(data, t), np.asarray(u, float).copy())
            u_tot = self.iface.feedforward(data, _rot(psi, _cols(u[:, 0], d * u[:, 1]), cs) + ff)
        else:
            u_tot = u + self.iface.feedforward(data, rdot)
        if self.omega_rate_limit is not None and self.mode == "physical":
            if self._last_omega is not None:
                dmax = self.omega_rate_limit * (t - self._t_last)
                u_tot[:, 1] = np.clip(u_tot[:, 1], self._last_omega - dmax, self._last_omega + dmax)
            else:
                u_tot[:, 1] = self.iface.yaw_rate(data)
            self._last_omega, self._t_last = u_tot[:, 1].copy(), t
        self.iface.apply(data, u_tot, rho1_exo=self._rho1(data, t) if self.mode == "exogenous" else None)
        om = u_tot[:, 1] if self.mode == "physical" else self._rho1(data, t)
        lim = getattr(self.iface, "omega_limit", None)
        self._demand = float(np.abs(om).max() / lim) if (lim and self.mode == "physical") else 0.0
        self._om_cmd = np.clip(om, -lim, lim) if (lim is not None and self.mode == "physical") else np.asarray(om)
        self._om_cmd_max = max(self._om_cmd_max, float(np.abs(om).max()))

    def after_control(self, data, t, control_dt):
        if self._pending is not None:  # the lag model one period ahead against the body
            _, nu0, u0 = self._pending
            d = getattr(self.iface, "d", HAND_OFFSET)
            target = _cols(u0[:, 0], d * u0[:, 1])
            t0 = t - control_dt
            if self.push_body is not None and self.push[0] <= t0 < self.push[1]:
                target[self.push_agent] += self.push_lag_target(data, t0)
            pred = _lag_step(nu0, target, self.omega, self.lag, control_dt)
            nu1 = self._slot_velocity(data, t)
            self._nu_err = max(self._nu_err, float(np.abs(nu1 - pred).max()))
            self._nu_max = max(self._nu_max, float(np.abs(nu1).max()))
            self._pending = None
        wz = self.iface.yaw_rate(data)
        self._yaw_rate_max = max(self._yaw_rate_max, float(np.abs(wz).max()))
        if self._om_cmd is not None:
            self._lag = max(self._lag, float(np.abs(wz - self._om_cmd).max()))

    def substep_runs(self, t, h, k):
        """Runs of substeps over which the push is constant (on or off), for :class:`sim.loop.PhysicsLoop`;
        None where a subclass's physics_substep does more than the push."""
        if type(self).physics_substep is not HandPointOrbit.physics_substep:
            return None
        return self._push_runs(t, h, k)

    def _push_runs(self, t, h, k):
        """The runs of substeps in [t, t + k h) over which the push is on or off throughout."""
        if self.push_body is None or t + (k - 1) * h < self.push[0] or t >= self.push[1]:
            return [k]  # the push neither starts nor ends in this period (t + j h is monotone in j)
        on = [self.push[0] <= t + j * h < self.push[1] for j in range(k)]
        runs = [1]
        for j in range(1, k):
            if on[j] == on[j - 1]:
                runs[-1] += 1
            else:
                runs.append(1)
        return runs

    def physics_substep(self, data, t):
        if self.push_body is None:
            return
        on = self.push[0] <= t < self.push[1]
        data.xfrc_applied[self.push_body, :2] = self.push_force if on else 0.0

    def positions(self, data):
        return data.site_xpos[self.iface.site_hand].copy()


@functools.lru_cache(maxsize=64)
def _lag_transition(omega: float, T: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(E_nu^T, E_target^T) of :func:`_lag_step`, one expm per (Omega, T, h) (read only)."""
    from scipy.linalg import expm

    A = omega * np.array([[0.0, 1.0], [-1.0, 0.0]]) - np.eye(2) / T
    M = np.zeros((4, 4))
    M[:2, :2], M[:2, 2:] = A * h, np.eye(2) * h / T
    E = expm(M)
    a, b = E[:2, :2].T, E[:2, 2:].T
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


def _lag_step(nu, target, omega: float, T: float, h: float) -> np.ndarray:
    """nu (N, 2) after h s of nu' = Omega J nu + (target - nu) / T, target held (exact)."""
    a, b = _lag_transition(float(omega), float(T), float(h))
    return nu @ a + target @ b


def _passive_forces_vanish(m: mujoco.MjModel) -> bool:
    """Whether the model's spring and damper forces are zero in every state: no joint stiffness or
    damping, no tendon, no flex, no fluid forces (the scene's passive stage then computes zeros)."""
    return (not np.any(m.jnt_stiffness) and not np.any(m.dof_damping) and m.ntendon == 0 and m.nflex == 0
            and float(m.opt.density) == 0.0 and float(m.opt.viscosity) == 0.0)


def _gravity_does_no_work(m: mujoco.MjModel, tol: float = 1e-12) -> bool:
    """Whether gravity's generalized force is zero in every pose: only slide joints across gravity
    and hinges along it (so no pose changes a body's height: the potential is constant), no free or
    ball joint, no gravity compensation. The scene's mj_rne then adds zeros for gravity."""
    g = np.asarray(m.opt.gravity, float)
    if not np.any(g):
        return True
    gn = g / np.linalg.norm(g)
    # a joint's axis in the world: its body's frame is the world's at every pose of the joints before it
    # only when they are slides across g and hinges along g; check the axes at the reference pose of
    # bodies hanging from the world (the scenes here: every agent's base attached to the world)
    if np.any(m.body_gravcomp) or np.any(m.body_parentid[m.jnt_bodyid] != 0) or np.any(m.body_quat[m.jnt_bodyid, 1:]):
        return False
    for j in range(m.njnt):
        axis = np.asarray(m.jnt_axis[j], float)
        kind = m.jnt_type[j]
        if kind == mujoco.mjtJoint.mjJNT_SLIDE and abs(axis @ gn) <= tol:
            continue
        if kind == mujoco.mjtJoint.mjJNT_HINGE and abs(abs(axis @ gn) - 1.0) <= tol:
            continue
        return False
    return True


def _derived(m: mujoco.MjModel, data: mujoco.MjData) -> None:
    """What the scenario reads of MuJoCo's derived quantities, up to date for qpos and qvel: site
    and body poses, the subtrees' centres of mass and the bodies' velocities cvel (the first stages
    of ``mj_forward``)."""
    mujoco.mj_kinematics(m, data)
    mujoco.mj_comPos(m, data)
    mujoco.mj_comVel(m, data)


class UnicycleOrbit(HandPointOrbit):
    """:class:`HandPointOrbit` with servo-driven unicycles (:class:`UnicycleInterface`).

    measure() brings MuJoCo's derived quantities up to date first (:func:`_derived`): after
    ``mj_step`` the site positions and velocities are those of the state *before* the step's
    integration (one physics step, 2 ms, old) while qpos is new, so the hand read without it lags
    by one physics step (2 mm of slot error at 1 m/s) and is rotated by a heading 2 ms newer: a
    sensing error of the rig, not of the model (it was most of the measured one-period error).

    The scenario reads joints and sites, never ``sensordata``, and no two geoms of its scene can
    touch (every contype and conaffinity is 0): its scene's model skips the sensor, contact and
    constraint stages (MuJoCo's disable flags; the same qpos and qvel, bit for bit, about 10 %
    less physics time at 1000 agents). A scene with a colliding geom keeps them. Likewise the
    spring and damper forces when no joint has stiffness or damping, and gravity when it does
    no work in any pose (slides across it, hinges along it): the same qpos and qvel, bit for bit,
    a few per cent less physics time."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        if self.frame == "slot" and self.lag is not None and self.omega_rate_limit is not None:
            raise ValueError("omega_rate_limit: not available with the servos in the plant (the per-step actuation "
                             f"realises the plant's lag exactly), got {self.omega_rate_limit!r}")
        m = self.model
        if (not (np.any(m.geom_contype) or np.any(m.geom_conaffinity)) and m.neq == 0 and not np.any(m.jnt_limited)
                and not np.any(m.dof_frictionloss) and m.ntendon == 0):
            D = mujoco.mjtDisableBit
            m.opt.disableflags |= int(D.mjDSBL_SENSOR) | int(D.mjDSBL_CONTACT) | int(D.mjDSBL_CONSTRAINT)
        D = mujoco.mjtDisableBit
        if _passive_forces_vanish(m):
            m.opt.disableflags |= int(D.mjDSBL_SPRING) | int(D.mjDSBL_DAMPER)
        if _gravity_does_no_work(m):
            m.opt.disableflags |= int(D.mjDSBL_GRAVITY)

    def substep_runs(self, t, h, k):
        """With the servos in the plant (slot frame, ``lag``) the setpoints are set at every physics
        step (:meth:`_set_servos`): one step a run; otherwise the push's runs."""
        if self.frame == "slot" and self.lag is not None:
            return None
        return self._push_runs(t, h, k)

    _fresh = None  # (id(data), data.time) of the state whose derived quantities after_control brought up to date

    def reset(self, data, rng):
        super().reset(data, rng)
        self._fresh = None

    def measure(self, data, t):
        if self._fresh != (id(data), float(data.time)):
            _derived(self.model, data)
        self._fresh = None
        return super().measure(data, t)

    def after_control(self, data, t, control_dt):
        """The lag model's check reads the hand's velocity of the new state: after ``mj_step`` the
        derived quantities are those of the integrator's last stage (RK4), not of the state it
        reached, so they are brought up to date first (once: the next tick's measure() reads the
        same state and skips its own). Read before it, the hand velocity was an RK4 stage old (about
        1e-3 m/s off), and kept for the next tick's measured x where the tick's time matched (3
        ticks in 4). What the scenario reads of them (site positions, the bodies' com-based
        velocities cvel, the subtrees' centres of mass) are the stages ``mj_kinematics``,
        ``mj_comPos`` and ``mj_comVel`` of ``mj_forward``, the same arithmetic (a test compares them
        with a full ``mj_forward`` bit for bit); the rest of it (inertia, actuation, accelerations)
        is 45 % of its time at 1000 agents and nothing here reads it (the next ``mj_step`` computes
        it again)."""
        _derived(self.model, data)
        self._fresh = (id(data), float(data.time))
        super().after_control(data, t, control_dt)

    # With the servos in the plant (slot frame, ``lag``) the robot realises the plant's actuator
    # exactly: at every physics step (not only at the control tick) it turns the held u into the
    # servo setpoints (v, omega) so that the hand's world velocity p_h' is a first-order lag of
    #     S(t) = R(psi(t)) diag(1, d) u + r'(t) + T r''(t) + T d omega^2 e(phi),
    # which is the plant's nu' = Omega J nu + (diag(1, d) u - nu) / T. The last term cancels the yaw
    # servo's centripetal part of the hand's acceleration (p_h = p_a + d e(phi), so p_h'' = servo
    # lag - d omega^2 e(phi)); it lies along the heading, so the setpoints stay a unicycle's
    # (v e(phi), omega). Computed once a tick, the slot's feedforward r' + T r'' would be held
    # while the slot turns (2 mm/s of drift a period on the orbit) and the centripetal term left
    # out (d omega^2: 10 m/s^2 at 10 rad/s): that was the lag model's measured one-period error.
    def actuate(self, data, t, u):
        if self.frame != "slot" or self.lag is None:
            return super().actuate(data, t, u)
        self._u_held = np.asarray(u, float).reshape(self.n, 2).copy()
        self._pending = (t, self._slot_velocity(data, t), self._u_held.copy())
        self._last_sub_demand, self._sub_demand = getattr(self, "_sub_demand", 0.0), 0.0
        self._set_servos(data, t)

    def physics_substep(self, data, t):
        super().physics_substep(data, t)
        if getattr(self, "_u_held", None) is not None and self.frame == "slot" and self.lag is not None \
                and t != self._servo_t:  # (the first substep's setpoints are actuate's, the state unchanged)
            self._set_servos(data, t)

    _servo_t = None

    def _servo_constants(self) -> dict:
        """What :meth:`_set_servos` computes from the step and the lag alone (once a run)."""
        k = getattr(self, "_servo_k", None)
        if k is None:
            h = float(self.model.opt.timestep)
            T = self.lag
            a = np.exp(-h / T)
            # weights e^{-(h - s)/T} on [0, h): their mean time, and the weighted means of e^{-s/T}
            # (h a / (T (1 - a))) and of e^{-2 s/T} (a)
            tw = h / (1 - a) - T
            ia = self.iface
            rng = self.model.actuator_ctrlrange
            ranges = [np.max(np.abs(rng[acts]), axis=1) for acts in (ia.act_x, ia.act_y, ia.act_phi)]
            sl = {key: _as_slice(getattr(ia, key)) for key in ("act_x", "act_y", "act_phi", "qpos_phi", "dof_phi")}
            k = self._servo_k = {
                "d": getattr(ia, "d", HAND_OFFSET), "T": T, "tw": tw, "m1": h * a / (T * (1 - a)), "m2": a,
                "relax": T * (1 - np.exp(-tw / T)), "lim": getattr(ia, "omega_limit", None), "range": ranges,
                # 1 / range per setpoint row (x, y, yaw) for the demand, and the slot angles' constant part
                "inv_range": 1.0 / np.stack(ranges), "base": 2 * np.pi * np.arange(self.n) / self.n,
                "ebase": np.exp(2j * np.pi * np.arange(self.n) / self.n),
                "sl": sl, "buf": np.empty((3, self.n))}
        return k

    def _servo_inputs(self):
        """Z = A + iB (N,) complex, of the held u (once a control period): the servos' target
        S(t) = R(psi) diag(1, d) u + r' - T Omega^2 r of :meth:`_set_servos` is R(a(t)) (-B, A) with a =
        psi - pi/2 the slot's angle on the orbit (r = R (cos a, sin a), r' = R Omega (-sin a, cos a),
        R(psi) = R(a) J^T), A = u1 + R Omega, B = d u2 + T Omega^2 R; and Z / d."""
        c = self._servo_ab
        if c is None or c[0] is not self._u_held:
            k = self._servo_constants()
            u = self._u_held
            Z = (u[:, 0] + self.radius * self.omega) + 1j * (k["d"] * u[:, 1] + k["T"] * self.omega ** 2 * self.radius)
            c = self._servo_ab = (self._u_held, Z, Z / k["d"])
        return c[1], c[2]

    _servo_ab = None

    def _set_servos(self, data, t):
        """The servo setpoints of the held u for the physics step [t, t + h) (comment above): the
        setpoints are held over the step, so the slot's motion is taken at the lag-weighted mean
        time of the step and the yaw servo's centripetal term d omega^2 at its lag-weighted mean
        over the step (omega relaxes to its setpoint with the same time constant T).

        In the heading's terms: with S = R(a) (-B, A) (:meth:`_servo_inputs`) and theta = a - phi,
        n(phi) . S = Re(Z e^{i theta}) and e(phi) . S = -Im(Z e^{i theta}); the heading at the mean
        time, phi = heading + relax omega0 + (tw - relax) w, makes theta = G - (tw - relax) w with G
        fixed over the step. One complex exponential a pass over the agents (this runs at every
        physics step)."""
        k = self._servo_constants()
        d, T, tw, m1, m2, relax = k["d"], k["T"], k["tw"], k["m1"], k["m2"], k["relax"]
        sl = k["sl"]
        self._servo_t = t
        Z, Zd = self._servo_inputs()
        ang = k["base"] + self.omega * (t + tw)  # the slot angles a at the step's mean time
        om0 = data.qvel[sl["dof_phi"]]
        G = ang - data.qpos[sl["qpos_phi"]] - relax * om0
        c1 = tw - relax
        w = om0  # the first guess of the heading at the mean time: heading + tw omega0
        for _ in range(2):  # the heading at the mean time, with omega relaxing to its setpoint
            w = (Zd * np.exp(1j * (G - c1 * w))).real
        th = G - c1 * w
        E = np.exp(1j * th)
        P = Zd * E
        w = P.real
        # omega(s) = w + (om0 - w) e^{-s/T}: the weighted mean of omega^2 over the step
        dw = om0 - w
        om2 = w * (w + 2 * m1 * dw) + m2 * dw * dw
        v = T * d * om2 - d * P.imag
        lim = k["lim"]
        if lim is not None:
            w = np.clip(w, -lim, lim)
        # v e(phi), phi = a - theta: e^{i a} = e^{i base} e^{i Omega (t + tw)} (one scalar exponential)
        # times the conjugate of e^{i theta} above, instead of a second pass of exponentials
        sxy = v * (k["ebase"] * cmath.exp(1j * self.omega * (t + tw)) * E.conjugate())
        buf = k["buf"]
        buf[0], buf[1], buf[2] = sxy.real, sxy.imag, w
        data.ctrl[sl["act_x"]], data.ctrl[sl["act_y"]], data.ctrl[sl["act_phi"]] = buf
        np.abs(buf, out=buf)
        buf *= k["inv_range"]
        ratio = float(buf.max())
        if ratio > self._sub_demand:
            self._sub_demand = ratio
        self._om_cmd = w
        wmax = float(np.abs(w).max())
        if wmax > self._om_cmd_max:
            self._om_cmd_max = wmax

    #: the not_covered entries a model-error channel covers (the run inside its region)
    model_error_keys = ("hand_velocity_model_error", "state_outside_the_lpv_model")

    def region_values(self, data, x) -> dict:
        """The quantities of the model-error region (:data:`MODEL_ERROR_REGION`) at this tick, max
        over the agents: |slot error|, |hand velocity| (inf-norms, from x), |u| of the period that
        just ended (the held u), |yaw rate| (measured)."""
        x = np.asarray(x, float)
        u = getattr(self, "_u_held", None)
        u = np.zeros((self.n, 2)) if u is None else u
        return {"slot_error_m": float(np.max(np.abs(x[:, :2]))),
                "hand_velocity_m_s": float(np.max(np.abs(x[:, 2:4]))) if x.shape[1] >= 4 else 0.0,
                "u_speed": float(np.max(np.abs(u[:, 0]))), "u_lateral": float(np.max(np.abs(u[:, 1]))),
                "yaw_rate_rad_s": float(np.max(np.abs(self.iface.yaw_rate(data)))),
                "axle_lateral_speed_m_s": float(np.max(np.abs(self._axle_lateral_speed(data))))}

    def _axle_lateral_speed(self, data) -> np.ndarray:
        """(N,) the axle's world velocity across the heading, n(phi) . p_a' (m/s)."""
        i = self.iface
        phi = i.heading(data)
        return -np.sin(phi) * data.qvel[i.dof_x] + np.cos(phi) * data.qvel[i.dof_y]

    def demand(self) -> float:
        """With the per-step setpoints: the largest |setpoint| / range of the servos over the last
        control period's physics steps and this tick's (the loop reads data.ctrl at the tick only)."""
        if self.frame == "slot" and self.lag is not None:
            return max(getattr(self, "_last_sub_demand", 0.0), getattr(self, "_sub_demand", 0.0))
        return super().demand()


# ===================================================================== network twin
def push_w(traj, model, plant, gain=None):
    """w(t) (N, nw) equivalent to the push force on a velocity-servo-driven body: a world force F
    on a body with servo gain kv is a velocity disturbance F / kv, i.e.
    w_i = diag(1, 1/d) R(phi_i)^T F / kv while the push lasts (B1 = B2). kv defaults to the gain
    of agent i's ``servo_x``; ``gain`` overrides it (N s/m)."""
    ev = traj.events
    i = ev["push_agent"]
    t0, t1 = ev["push_window"]
    F = np.asarray(ev["push_force_N"], dtype=float)
    kv = float(gain) if gain is not None else -model.actuator(f"agent{i}/servo_x").biasprm[2]
    d = float(model.site_pos[model.site(f"agent{i}/hand").id][0])
    qa = model.joint(f"agent{i}/yaw").qposadr[0]
    phi_t = traj.qpos[:, qa]
    N = traj.n_agents

    def w(t):
        out = np.zeros((N, plant.nw))
        if t0 <= t < t1:
            phi = np.interp(t, traj.t, phi_t)
            c, s = np.cos(phi), np.sin(phi)
            v = F / kv
            out[i] = [c * v[0] + s * v[1], (-s * v[0] + c * v[1]) / d]
        return out

    return w


def orbit_camera(traj) -> mujoco.MjvCamera:
    """A fixed camera looking down on the orbit (radius from the scenario's events)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    r = float(traj.events.get("orbit_radius", 2.0))
    cam.lookat[:] = (0.0, 0.0, 0.0)
    cam.distance = 2.5 * r + 1.0
    cam.azimuth = 90.0
    cam.elevation = -58.0
    if r > 10.0:  # a large formation (hundreds of agents): (nearly) straight down, the whole ring in view
        cam.elevation = -89.0  # at the same distance: the far clipping plane is 50 model extents
    return cam


# ===================================================================== fidelity
class _UnicycleRig:
    def __init__(self):
        self.scene = build_scene(ROBOT, 1)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.iface = UnicycleInterface(self.model, 1, mode="physical", omega_limit=None)

    def xi_at(self, qpos: np.ndarray) -> np.ndarray:
        i = self.iface
        self.data.qpos[i.qpos_x] = qpos[0]
        self.data.qpos[i.qpos_y] = qpos[1]
        self.data.qpos[i.qpos_phi] = qpos[2]
        mujoco.mj_kinematics(self.model, self.data)
        return i.state(self.data)[0]

    def xidot(self, xi: np.ndarray, u: np.ndarray, phi: float, dt: float = 1e-4) -> np.ndarray:
        """x' from MuJoCo's kinematics at hand-point state xi, input u, heading phi: central
        differences in time along the servo setpoint velocity (mj_integratePos, site positions
        from mj_kinematics), Richardson-extrapolated (error O(dt^4))."""
        i = self.iface
        p_h = np.array([np.cos(phi) * xi[0] - np.sin(phi) * xi[1],
                        np.sin(phi) * xi[0] + np.cos(phi) * xi[1]])
        i.place(self.data, p_h[None, :], phi)
        sel = [i.qpos_x[0], i.qpos_y[0], i.qpos_phi[0]]
        q0 = np.zeros(self.model.nq)
        q0[sel] = [self.data.qpos[i.qpos_x][0], self.data.qpos[i.qpos_y][0], phi]
        sp = i.servo_setpoints(self.data, u[None, :])[0]
        qvel = np.zeros(self.model.nv)
        qvel[[i.dof_x[0], i.dof_y[0], i.dof_phi[0]]] = sp

        def central(step):
            qp, qm = q0.copy(), q0.copy()
            mujoco.mj_integratePos(self.model, qp, qvel, step)
            mujoco.mj_integratePos(self.model, qm, qvel, -step)
            return (self.xi_at(qp[sel]) - self.xi_at(qm[sel])) / (2 * step)

        return (4 * central(dt) - central(2 * dt)) / 3


def linearise(plant, rho1: float, phi: float = 0.3, eps: float = 1e-2,
                       v0: float = 0.0, rig: _UnicycleRig | None = None):
    """Continuous (A, B) of the MuJoCo hand-point kinematics at x = 0, u = (v0, rho1).

    Central differences with a large step eps are exact here: x' is bilinear in (x, u)."""
    rig = rig or _UnicycleRig()
    x0 = np.zeros(2)
    u0 = np.array([v0, rho1])
    A = central_jacobian(lambda x: rig.xidot(x, u0, phi), x0, eps)
    B = central_jacobian(lambda u: rig.xidot(x0, u, phi), u0, eps)
    return A, B


def exactness(plant, n_samples: int = 50, rng: np.random.Generator | int | None = 0) -> float:
    """max over random (x, u, phi) of |x'_mujoco - (A(omega) x + B u)| / (|x'| + 1e-12)."""
    rng = np.random.default_rng(rng)
    rig = _UnicycleRig()
    worst = 0.0
    for _ in range(n_samples):
        xi = rng.uniform(-2, 2, 2)
        u = np.array([rng.uniform(-1, 1), rng.uniform(-5, 5)])
        phi = rng.uniform(-np.pi, np.pi)
        f = rig.xidot(xi, u, phi)
        lpv = plant.part("A_a1", [u[1], 0.5]) @ xi + plant.part("B_a2", [u[1], 0.5]) @ u
        worst = max(worst, float(np.linalg.norm(f - lpv) / (np.linalg.norm(lpv) + 1e-12)))
    return worst


def table(plant, rhos) -> list[dict]:
    rig = _UnicycleRig()
    rows = []
    for r in rhos:
        A_ref = plant.part("A_a1", [r, 0.5])
        B_ref = plant.part("B_a2", [r, 0.5])
        A, B = linearise(plant, r, rig=rig)
        # A(0) = 0: the relative error is then measured against ||B||
        scale = max(np.linalg.norm(A_ref), np.linalg.norm(B_ref))
        rows.append({"rho1": float(r),
                     "A_rel": float(np.linalg.norm(A - A_ref) / scale),
                     "B_rel": rel(B, B_ref)})
    return rows


def rotation_zoh_step(A: np.ndarray, B: np.ndarray, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """One exact ZOH step of x' = A x + B u for A = w J, J = [[0, 1], [-1, 0]] (closed form:
    expm(w J h) = cos(wh) I + sin(wh) J, int_0^h expm(w J s) ds = (sin(wh) I + (1 - cos(wh)) J) / w)."""
    w = float(A[0, 1])
    c, s = math.cos(w * h), math.sin(w * h)
    if abs(w * h) < 1e-8:
        g, k = h, 0.5 * w * h * h
    else:
        g, k = s / w, (1 - c) / w
    b = B @ u  # G = g I + k J, Ad = c I + s J
    x0, x1 = float(x[0]), float(x[1])
    return np.array([c * x0 + s * x1 + (g * b[0] + k * b[1]), -s * x0 + c * x1 + (-k * b[0] + g * b[1])])


def trajectory_errors(plant, amplitudes, seconds: float = 4.0) -> list[dict]:
    """Same input u(t) = amp * shape(t) through MuJoCo's servo-driven unicycle (physical mode)
    and through (1) the quasi-LPV model with rho1 = u2 (exact up to the servo lag) and (2) the
    frozen linear model at rho1 = 0; relative error of x, starting from x(0) = 0."""
    rig = _UnicycleRig()
    m, d, iface = rig.model, rig.data, rig.iface
    h = m.opt.timestep
    steps = int(round(seconds / h))
    t = np.arange(steps) * h
    shape = input_sequence(t, 2) * np.array([1.0, 2.0])  # (v peak 1 m/s, omega peak 2 rad/s) per unit amp
    Bm = plant.part("B_a2", [0.0, 0.5])
    A0 = plant.part("A_a1", [0.0, 0.5])
    out = []
    for amp in amplitudes:
        u = amp * shape
        mujoco.mj_resetData(m, d)
        iface.place(d, np.zeros((1, 2)), 0.0)  # hand point at the origin: x(0) = 0
        mujoco.mj_forward(m, d)
        x_mj = np.zeros((steps + 1, 2))
        x_q = np.zeros((steps + 1, 2))
        x_mj[0] = iface.state(d)[0]
        x_q[0] = x_mj[0]
        for k in range(steps):
            iface.apply(d, u[k][None, :])
            mujoco.mj_step(m, d)
            x_mj[k + 1] = iface.state(d)[0]
            x_q[k + 1] = rotation_zoh_step(plant.part("A_a1", [u[k, 1], 0.5]), Bm, x_q[k], u[k], h)
        x_f = lpv_zoh_sim(A0, Bm, u, h, x0=x_mj[0])
        # compare the motion (x - x0): the start offset is common and exact
        dm, dq, df = x_mj - x_mj[0], x_q - x_mj[0], x_f - x_mj[0]
        scale = max(np.max(np.abs(dq)), 1e-300)
        out.append({"amplitude": float(amp),
                    "rel_error_quasi_lpv": float(np.max(np.abs(dm - dq)) / scale),
                    "rel_error_frozen_rho1_0": float(np.max(np.abs(dm - df)) / scale)})
    return out


def fidelity_report(plant, quick: bool = False) -> dict:
    """Linearisation table over rho1, exactness away from the operating point, trajectory errors."""
    amps = np.logspace(-3, 1, 5 if quick else 9)
    rhos = np.linspace(-5.0, 5.0, 3 if quick else 11)
    tab = table(plant, rhos)
    traj = trajectory_errors(plant, amps, seconds=1.0 if quick else 4.0)
    worst = max(max(r["A_rel"], r["B_rel"]) for r in tab)
    exact = exactness(plant, 10 if quick else 50)
    summary = {"worst_rel_error_linearisation": worst,
               "exactness_residual_random_states": exact, "target": 1e-8,
               "meets_target": bool(max(worst, exact) < 1e-8)}
    me = model_error_report(quick=quick)
    summary["model_error_gain"] = me["gain"]
    summary["model_error_residual"] = me["residual"]
    return {"linearisation": tab, "trajectory": traj, "summary": summary, "actuators": servo_steps(), "model_error": me}


def servo_steps(size: float = 0.5) -> dict:
    """The rig's velocity servos against the lag the physical plant models: a step of ``size`` on
    each servo setpoint from rest, its measured 63 % time, beside M_jj / kv and the plant's T."""
    rig = _UnicycleRig()
    m, d, i = rig.model, rig.data, rig.iface
    h = m.opt.timestep
    out = {}
    for name, act, dof in (("slide_x", i.act_x[0], i.dof_x[0]), ("yaw", i.act_phi[0], i.dof_phi[0])):
        mujoco.mj_resetData(m, d)
        d.ctrl[:] = 0.0
        d.ctrl[act] = size
        t63 = None
        for k in range(1, 200):
            mujoco.mj_step(m, d)
            if t63 is None and d.qvel[dof] >= 0.632 * size:
                t63 = k * h
        out[name] = {"t63_s": t63, "inertia_over_kv_s": float(m.dof_M0[dof] / -m.actuator_biasprm[act, 2])}
    phys = lpvctrl.load_plant("unicycle_physical")
    T = plant_lag(phys)
    worst = max(v["t63_s"] or np.inf for v in out.values())
    return {"servos": out, "plant": phys.name, "plant_lag_s": T, "timestep_s": h,
            "covered": bool(T is not None and worst <= T + h)}


#: the state region over which the model-error gain of the physical plant is measured (and which
#: the envelope watches in each run: ``model_error_region[...]``): bounds on |slot error| (m),
#: |slot-frame hand velocity| (m/s), |u1| (m/s), |u2| (0.1 m/s per unit), |yaw rate| (rad/s, the
#: yaw servo's range), |the axle's sideways speed| (m/s: the slides lag a heading that turns),
#: any heading, the servos inside their ranges (actuator_demand <= 1)
MODEL_ERROR_REGION = {"slot_error_m": 0.3, "hand_velocity_m_s": 3.0, "u_speed": 6.0, "u_lateral": 30.0,
                      "yaw_rate_rad_s": 20.0, "axle_lateral_speed_m_s": 1.0}


def model_error_samples(plant, n_samples: int = 2000, rng=0, region=None):
    """One-period samples (x, u, x_rig, x_lpv, hidden) of the physical rig (:class:`UnicycleOrbit`
    with the plant's lag, its per-step actuation, MuJoCo's integrator) against the slot-frame
    plant, for :func:`sim.fidelity.model_error_gain`: Omega at the box's ends and middle; x, u
    uniform in ``region`` (default :data:`MODEL_ERROR_REGION`); hidden state: the heading off the
    slot frame (any) and the axle's sideways speed (uniform within its bound; the yaw rate then
    follows from the hand's velocity, and samples beyond the yaw-rate bound are dropped); a tenth
    of the samples at x = 0, u = 0 (the residual). Samples whose servo
    setpoints leave their ranges are dropped: the envelope's actuator_demand refuses them."""
    from ..lpvfit import lpv_period_map, lpv_period_step

    reg = dict(MODEL_ERROR_REGION if region is None else region)
    rng = np.random.default_rng(rng)
    T = plant_lag(plant)
    if T is None:
        raise ValueError(f"plant {plant.name!r}: expected the slot-frame plant with its servos (n = 4)")
    h = 0.01
    d = HAND_OFFSET
    oms = sorted({float(plant.box.lower[0]), float(plant.box.upper[0]), float(np.mean(plant.box.lower + plant.box.upper) / 2)})
    out = []
    for Om in oms:
        ag = UnicycleOrbit(1, radius=2.0, speed=2.0 * Om, frame="slot", lag=T, omega_limit=None, push_agent=None)
        m = ag.model
        data = mujoco.MjData(m)
        k = int(round(h / m.opt.timestep))
        period_map = lpv_period_map(plant, [Om], h)  # the plant's exact step at this Omega, for every sample
        for j in range(n_samples // len(oms)):
            rest = j % 10 == 0
            e = np.zeros(2) if rest else rng.uniform(-1, 1, 2) * reg["slot_error_m"]
            nu = np.zeros(2) if rest else rng.uniform(-1, 1, 2) * reg["hand_velocity_m_s"]
            u = np.zeros(2) if rest else rng.uniform(-1, 1, 2) * np.array([reg["u_speed"], reg["u_lateral"]])
            phi_rel = float(rng.uniform(-np.pi, np.pi))
            side = float(rng.uniform(-1, 1) * reg["axle_lateral_speed_m_s"])
            t0 = float(rng.uniform(0.0, 10.0))
            mujoco.mj_resetData(m, data)
            r, rdot = orbit_slots(t0, 1, ag.radius, ag.omega)
            psi = slot_frame(t0, 1, ag.omega)
            phi = psi + phi_rel
            nvec = np.array([-np.sin(phi[0]), np.cos(phi[0])])
            vh = rdot[0] + _rot(psi, nu[None])[0]
            om = float((nvec @ vh - side) / d)  # hand velocity = axle velocity + d omega n(phi)
            if abs(om) > reg["yaw_rate_rad_s"]:
                continue
            ag.iface.place(data, r + _rot(psi, e[None]), phi)
            va = vh - d * om * nvec
            i = ag.iface
            data.qvel[i.dof_x[0]], data.qvel[i.dof_y[0]], data.qvel[i.dof_phi[0]] = va[0], va[1], om
            x = np.concatenate([e, nu])
            ag._sub_demand = 0.0
            ag.actuate(data, t0, u[None])
            for s in range(k):
                ag.physics_substep(data, t0 + s * m.opt.timestep)
                mujoco.mj_step(m, data)
            if max(ag._sub_demand, ag._last_sub_demand) > 1.0:
                continue
            xr = ag.measure(data, t0 + h)[0][0]
            xl = lpv_period_step(plant, [Om], x, u, h, period_map=period_map)
            out.append((x, u, xr, xl, {"Omega": Om, "heading_off_slot_rad": phi_rel, "yaw_rate_rad_s": om,
                                       "axle_lateral_speed_m_s": side}))
    return out


def model_error_report(plant=None, quick: bool = False) -> dict:
    """The model-error gain of the physical unicycle (:func:`sim.fidelity.model_error_gain` over
    :func:`model_error_samples`), with its region and what it was measured against."""
    from ..lpvfit import model_error_gain

    plant = plant or lpvctrl.load_plant("unicycle_physical")
    samples = model_error_samples(plant, 300 if quick else 6000)
    rig = build_scene(ROBOT, 1).model
    rep = model_error_gain(samples, 0.01)
    rep.update(plant=plant.name, region=dict(MODEL_ERROR_REGION), integrator=mujoco.mjtIntegrator(rig.opt.integrator).name,
               physics_step_s=float(rig.opt.timestep), on="state",
               what="one control period (10 ms, u held, w = 0) of the rigid body from a state that reads (x, u), "
                    "against the slot-frame plant's exact step; region: " + ", ".join(
                        f"|{k}| <= {v:g}" for k, v in MODEL_ERROR_REGION.items()) + ", any heading, servos in range")
    return rep


def hand_point_plot(rep: dict, ax_lin, ax_traj) -> None:
    """The two fidelity panels of a hand-point robot (rho1 table; quasi-LPV and frozen errors)."""
    tab = rep["linearisation"]
    r = [x["rho1"] for x in tab]
    ax_lin.semilogy(r, [max(x["A_rel"], 1e-17) for x in tab], "o-", label="A")
    ax_lin.semilogy(r, [max(x["B_rel"], 1e-17) for x in tab], "s--", label="B")
    ax_lin.set_xlabel("rho1 (yaw rate, rad/s)")
    tr = rep["trajectory"]
    a = [x["amplitude"] for x in tr]
    ax_traj.loglog(a, [x["rel_error_quasi_lpv"] for x in tr], "o-", label="quasi-LPV (rho1 = u2)")
    ax_traj.loglog(a, [x["rel_error_frozen_rho1_0"] for x in tr], "s--", label="frozen rho1 = 0")
    ax_traj.set_xlabel("input amplitude (x 1 m/s, x 2 rad/s)")


def plant_lag(plant) -> float | None:
    """The actuator time constant T of a slot-frame plant that models its servos (n = 4, state
    [slot error; slot-frame hand velocity], A's lower-right block Omega J - I / T), else None."""
    if plant.n != 4:
        return None
    A = plant.modal(plant.box.lower, 0.0)["A1"]
    return float(-1.0 / A[2, 2]) if A[2, 2] < 0 else None


# ===================================================================== registration
class Unicycle(Robot):
    """Kinematic unicycles on slide-x/slide-y/hinge-z with velocity servos, in the obstacle arena
    (attached at the arena origin, so their slide joints read world x, y directly)."""

    name = NAME
    plant = "unicycle"
    #: the plant the physical controller is designed and certified for (the slot-frame model;
    #: its [design] table holds the design options)
    physical_plant = "unicycle_physical"
    #: the demo's stress scenario: a push that drives the servos past their ranges (10 m/s, 20 rad/s)
    stress = {"push_force": (0.0, 1500.0)}
    scenario_axes = ("push_force", "push_start", "push_duration", "push_agent", "mode", "omega_rate_limit")
    robot_file = "unicycle/robot.xml"
    env_file = "arena/arena.xml"
    defaults = {"agents": 5, "seconds": 12.0, "render_seconds": 12.0, "compare_seconds": 10.0,
                "demo_cases": [(5, 12.0), (30, 12.0)], "video": "unicycle_orbit"}
    render_lift = 0.12
    render_edge_width = 0.012
    #: beyond 64 agents: the chassis and the hand marker (2 of the 7 geoms; the orbit is then >= 4.6 m
    #: in radius, a robot a few pixels across in the video)
    far_view_geoms = ("chassis", "hand_marker")

    def interface(self, model, n_agents, plant=None, **kw):
        return UnicycleInterface(model, n_agents, **kw)

    def scenario(self, n_agents, plant, **kw):
        if plant is not None and self.plant_role(plant) == "physical":  # by content, not by name
            kw.setdefault("frame", "slot")
            # no yaw-rate box in the slot-frame model: the limit is the yaw servo's own range,
            # which the envelope monitor checks (actuator_demand)
            kw.setdefault("omega_limit", None)
            T = plant_lag(plant)
            if T is not None:
                kw.setdefault("lag", T)
        return UnicycleOrbit(n_agents, **kw)

    def disturbance_start(self, events):
        return float(events["push_window"][0])

    def input_limits(self, agents):
        """The velocity servos' ranges in u = (hand speed, hand lateral speed / d): |u1| <= the
        x servo's range (m/s), |u2| <= the yaw servo's range, or the yaw-rate limit when one is
        set (rad/s). With the heading on the slot these are the servo commands less the orbit's
        feedforward, so they are a guide: the envelope's actuator_demand is the exact check."""
        m, i = agents.model, agents.iface
        v = float(np.max(np.abs(m.actuator_ctrlrange[i.act_x[0]])))
        om = float(np.max(np.abs(m.actuator_ctrlrange[i.act_phi[0]])))
        if i.omega_limit is not None:
            om = min(om, float(i.omega_limit))
        return np.array([v, om])

    def compare_kwargs(self):
        # the network simulation needs rho1 exogenous (the measured yaw rate breaks the rate bound)
        return {"mode": "exogenous"}

    def network_inputs(self, traj, model, plant):
        if traj.events.get("mode") != "exogenous":
            raise ValueError("traj: the network comparison needs the exogenous-rho1 mode (b); "
                             "the physical mode's measured rho1 breaks the rate bound")
        return lpvctrl.signals.paper_unicycle(), push_w(traj, model, plant)

    def fidelity_report(self, plant, quick=False):
        return fidelity_report(plant, quick)

    def fidelity_plot(self, rep, ax_lin, ax_traj):
        hand_point_plot(rep, ax_lin, ax_traj)

    def camera(self, traj):
        return orbit_camera(traj)


#: the registered unicycle (what its scenarios and rigs build their scenes of)
ROBOT = register(Unicycle())
