"""The differential-drive robot with real wheels (issue 7 item 4): LPV interface, orbit scenario,
fidelity rig, camera and push-as-disturbance map, registered as ``"diffdrive"`` (model
``models/diffdrive/``, plant ``unicycle``).

The rigid body: a chassis on a free joint, two rubber-tyred hinge wheels (radius r, track b)
driven by velocity-servo motors (gain kv, torque limit), a frictionless ball caster, contacts and
friction with the floor. No force acts on it but gravity, the contacts and the wheel motors.

LPV interface: the hand-point model of the kinematic unicycle (MATH §7.1), so the unicycle plant
and its controllers apply unchanged:
    u = (v, omega)  ->  wheel speed setpoints  (v -+ omega b / 2) / r  (left, right),
    x_i = R(phi_i)^T (p_h,i - r_i(t))  (hand site, d = 0.1 m ahead of the axle),
    rho1 = the measured yaw rate (world z component of the chassis angular velocity),
    rho2 = |cos 5t| (exogenous, schedules the delay only).
The model holds exactly only for rolling without slip and ideal wheel servos; the fidelity report
(:func:`fidelity_report`) measures how far the wheeled body departs from it: the steady-state
input map over rho1, trajectory errors against input amplitude, wheel slip (rim speed against
the ground speed of the wheel centre) and the wheel servos' step response (lag). There is no
paper-faithful mode (b): the wheels cannot move the hand point holonomically. The network twin
(``sim.compare``) therefore runs at the orbit's operating point, rho1 = the orbit rate
(:func:`orbit_schedule`), with the push as w (:func:`push_w`).

On the physical (slot-frame) plant ``diffdrive_physical`` the rig is made to realise that
plant's world-frame servo lag (issue 19): the command carries the body-frame lag's rotation term
(:meth:`DiffDriveOrbit.lag_frame_correction`), the setpoints roll on the contact's rolling radius
and make up for the servos' droop under the centripetal moment and the tyres' side creep
(:meth:`DiffDriveInterface.wheel_setpoints`), the hand velocity and the feedforward are taken
where MuJoCo's integrator puts them (h / 2 ahead), and the robots start at their steady heading.
Each is measured in ``tests/test_diffdrive_twin.py``; docs/hold-and-actuators.md has the sizes.
"""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np

import lpvctrl

from ..lpvfit import input_sequence, lpv_zoh_sim
from ..scenes import MODELS_DIR, build_scene
from .base import Robot, register
from .unicycle import (
    HAND_OFFSET, HandPointOrbit, hand_feedforward, hand_state, orbit_camera, orbit_slots,
    rotation_zoh_step,
)

__all__ = [
    "NAME", "DiffDriveInterface", "DiffDriveOrbit", "push_w", "orbit_schedule", "anchors", "input_map_table",
    "trajectory_errors", "step_response", "fidelity_report", "fidelity_plot", "DiffDrive", "ROBOT",
]

NAME = "diffdrive"
ROBOT_FILE = "diffdrive/robot.xml"
#: push on the pushed agent (world N, over 0.3 s): a shove the tyres hold without skidding. Measured
#: on one robot rolling at 1 m/s with a side push: 5 and 10 N turn it at 0.09 and 0.18 rad/s as
#: :func:`push_w` predicts (0.087, 0.173) with side slip < 5 mm/s; 15 N already skids it (yaw rate
#: 1.1 rad/s), 20 N spins it round. The unicycle's 60 N would throw this 2.9 kg robot across the floor.
PUSH_FORCE = (0.0, 8.0)


@functools.lru_cache(maxsize=1)
def rest_height() -> float:
    """Axle height at rest (m): the robot file's ``orbit`` keyframe (r less the static penetration)."""
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / ROBOT_FILE))
    return float(m.key("orbit").qpos[2])


@functools.lru_cache(maxsize=1)
def side_creep() -> float:
    """k_s (s): the axle's side slip per unit v omega in a steady turn, v_lat = -k_s v omega,
    measured on one robot of the assembled scene (``build_scene``, the runs' floor): started
    rolling at v = 1 m/s, omega = 0.5 rad/s with its wheel setpoints held there, averaged over
    1.2-1.5 s (steady to 1e-10). The tyres hold the centripetal force M v omega through soft
    contacts, which creep in proportion to the force they carry; the interface makes up for it
    (:meth:`DiffDriveInterface.creep_compensation`)."""
    m = build_scene(ROBOT, 1).model
    d = mujoco.MjData(m)
    p = "agent0/"
    r = float(m.geom(p + "tyre_left").size[0])
    b = float(m.body(p + "wheel_left").pos[1] - m.body(p + "wheel_right").pos[1])
    q, dof = m.joint(p + "root").qposadr[0], m.joint(p + "root").dofadr[0]
    v, om = 1.0, 0.5
    d.qpos[q:q + 7] = [0.0, 0.0, rest_height(), 1.0, 0.0, 0.0, 0.0]
    d.qvel[dof:dof + 6] = [v, 0.0, 0.0, 0.0, 0.0, om]
    wl, wr = (v - om * b / 2) / r, (v + om * b / 2) / r
    d.qvel[m.joint(p + "wheel_left").dofadr[0]], d.qvel[m.joint(p + "wheel_right").dofadr[0]] = wl, wr
    d.ctrl[m.actuator(p + "motor_left").id], d.ctrl[m.actuator(p + "motor_right").id] = wl, wr
    h = m.opt.timestep
    steps, n_avg = int(round(1.5 / h)), int(round(0.3 / h))
    quat = slice(q + 3, q + 7)
    acc = np.zeros(3)
    for k in range(steps):
        mujoco.mj_step(m, d)
        if k >= steps - n_avg:
            phi = float(_yaw(d.qpos[quat][None])[0])
            c, s = np.cos(phi), np.sin(phi)
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, d.qpos[quat])
            acc += [c * d.qvel[dof] + s * d.qvel[dof + 1], -s * d.qvel[dof] + c * d.qvel[dof + 1],
                    (R.reshape(3, 3) @ d.qvel[dof + 3:dof + 6])[2]]
    fwd, lat, yaw = acc / n_avg
    return float(-lat / (fwd * yaw))


def _yaw(quat: np.ndarray) -> np.ndarray:
    """Heading (N,) of unit quaternions (N, 4) (w, x, y, z): the yaw of the body x axis."""
    w, x, y, z = quat.T
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _rotmats(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4)."""
    out = np.empty((quat.shape[0], 9))
    for i, q in enumerate(quat):
        mujoco.mju_quat2Mat(out[i], q)
    return out.reshape(-1, 3, 3)


class DiffDriveInterface:
    """The LPV interface of ``n_agents`` differential-drive robots in one MuJoCo model.

    model: scene with agent i's free joint ``agent{i}/root``, hinges ``wheel_left``,
    ``wheel_right``, actuators ``motor_left``, ``motor_right`` and site ``hand``; mode: only
    ``"physical"`` (rho1 = measured yaw rate); omega_limit: saturate the commanded yaw rate to
    +-omega_limit (None: no saturation). Wheel radius r, track b and the motor gain kv are read
    from the model (geom ``tyre_left``, the wheel bodies, ``motor_left``).
    """

    nx, nu, ny, nw = 2, 2, 2, 2

    def __init__(self, model: mujoco.MjModel, n_agents: int, mode: str = "physical",
                 d: float = HAND_OFFSET, omega_limit: float | None = 5.0,
                 prefixes: list[str] | None = None, compensate_creep: bool = False):
        if mode != "physical":
            raise ValueError(f"mode: expected 'physical' (the wheels cannot realise the exogenous "
                             f"mode), got {mode!r}")
        self.model = model
        self.mode = mode
        self.d = float(d)
        self.omega_limit = omega_limit
        self.n_agents = int(n_agents)
        prefixes = prefixes if prefixes is not None else [f"agent{i}/" for i in range(self.n_agents)]
        if len(prefixes) != self.n_agents:
            raise ValueError(f"prefixes: expected {self.n_agents}, got {len(prefixes)}")
        root = [model.joint(p + "root") for p in prefixes]
        self.qpos_root = np.array([j.qposadr[0] for j in root])
        self.dof_root = np.array([j.dofadr[0] for j in root])
        self.dof_left = np.array([model.joint(p + "wheel_left").dofadr[0] for p in prefixes])
        self.dof_right = np.array([model.joint(p + "wheel_right").dofadr[0] for p in prefixes])
        self.act_left = np.array([model.actuator(p + "motor_left").id for p in prefixes])
        self.act_right = np.array([model.actuator(p + "motor_right").id for p in prefixes])
        self.site_hand = np.array([model.site(p + "hand").id for p in prefixes])
        self.body = np.array([model.body(p + "base").id for p in prefixes])
        p0 = prefixes[0]
        self.r = float(model.geom(p0 + "tyre_left").size[0])
        self.b = float(model.body(p0 + "wheel_left").pos[1] - model.body(p0 + "wheel_right").pos[1])
        self.kv = float(model.actuator(p0 + "motor_left").gainprm[0])
        self.torque_limit = float(model.actuator(p0 + "motor_left").forcerange[1])
        # the soft contact's point sits midway through its static penetration: the wheels roll on
        # r_roll = r - (r - z_rest) / 2, not on r (straight at wheel speed w: v = w r_roll)
        self.r_roll = self.r - (self.r - rest_height()) / 2
        # the robot's mass M and its centre of mass x_c along the heading from the axle (< 0: behind)
        parts = [model.body(p0 + n) for n in ("base", "wheel_left", "wheel_right")]
        self.mass = float(sum(b.mass[0] for b in parts))
        self.x_com = float(sum(b.mass[0] * (b.ipos[0] + (b.pos[0] if b.name != p0 + "base" else 0.0))
                               for b in parts) / self.mass)
        #: the tyres' side creep, v_lat = -creep v omega (:func:`side_creep`), s
        self.creep = side_creep()
        #: make up for the creep in the yaw setpoint (:meth:`creep_compensation`): the hand's velocity
        #: is then the commanded one and the yaw rate is not (the slot-frame plant, in which the yaw
        #: rate is no parameter); off, the yaw rate is the commanded one (the body-frame plant's rho1)
        self.compensate_creep = bool(compensate_creep)
        #: the wheels' top ground speed (ctrlrange), m/s
        self.v_max = float(np.max(np.abs(model.actuator(p0 + "motor_left").ctrlrange))) * self.r_roll
        offs = np.array([model.site_pos[s] for s in self.site_hand])
        if not np.allclose(offs, [self.d, 0.0, 0.0]):
            raise ValueError(f"model: the hand site must be d = {self.d} m ahead of the axle, got {offs}")
        # the index arrays the state reads use at every step (fixed for the model)
        self._i_pos = self.qpos_root[:, None] + np.arange(3)
        self._i_quat = self.qpos_root[:, None] + np.arange(3, 7)
        self._i_lin = self.dof_root[:, None] + np.arange(3)
        self._i_ang = self.dof_root[:, None] + np.arange(3, 6)
        self._i_wheels = np.stack([self.dof_left, self.dof_right], axis=1)

    # ---------------------------------------------------------------- state
    def _quat(self, data) -> np.ndarray:
        return data.qpos[self._i_quat]

    def heading(self, data: mujoco.MjData) -> np.ndarray:
        """phi (N,), rad: the yaw of the chassis (from qpos, current after any step)."""
        return _yaw(self._quat(data))

    def hand(self, data: mujoco.MjData) -> np.ndarray:
        """Hand-point positions p_h (N, 2), world frame, from qpos (axle + d R e_x)."""
        pos = data.qpos[self._i_pos]
        R = _rotmats(self._quat(data))
        return (pos + self.d * R[:, :, 0])[:, :2]

    def state(self, data: mujoco.MjData, ref=None) -> np.ndarray:
        """LPV state x = R(phi)^T (p_h - ref): (N, 2); ref (N, 2) or None (the origin)."""
        return hand_state(self.heading(data), self.hand(data), ref)

    def body_velocity(self, data: mujoco.MjData) -> np.ndarray:
        """(v_forward, v_lateral, yaw rate) (N, 3) of the axle midpoint, in the heading frame."""
        quat = self._quat(data)
        R = _rotmats(quat)
        lin = data.qvel[self._i_lin]
        ang_z = np.einsum("nj,nj->n", R[:, 2], data.qvel[self._i_ang])  # (R omega_body)_z
        phi = _yaw(quat)
        c, s = np.cos(phi), np.sin(phi)
        out = np.empty((lin.shape[0], 3))
        out[:, 0] = c * lin[:, 0] + s * lin[:, 1]
        out[:, 1] = -s * lin[:, 0] + c * lin[:, 1]
        out[:, 2] = ang_z
        return out

    def yaw_rate(self, data: mujoco.MjData) -> np.ndarray:
        """Measured yaw rate (N,), rad/s: the scheduling parameter rho1."""
        return self.body_velocity(data)[:, 2]

    def wheel_speeds(self, data: mujoco.MjData) -> np.ndarray:
        """(left, right) wheel angular speeds (N, 2), rad/s."""
        return data.qvel[self._i_wheels]

    def odometry(self, data: mujoco.MjData) -> np.ndarray:
        """(v, omega) (N, 2) the wheel speeds would give when rolling without slip."""
        w = self.wheel_speeds(data)
        out = np.empty_like(w)
        out[:, 0] = self.r * (w[:, 0] + w[:, 1]) / 2
        out[:, 1] = self.r * (w[:, 1] - w[:, 0]) / self.b
        return out

    def slip(self, data: mujoco.MjData, body_velocity: np.ndarray | None = None) -> dict:
        """Wheel slip: longitudinal slip speed r theta' - (ground speed of the wheel centre along
        the heading) per wheel (N, 2) and the lateral (side-slip) speed of the axle (N,), m/s.
        body_velocity: :meth:`body_velocity` of this state, where the caller has it."""
        v = self.body_velocity(data) if body_velocity is None else body_velocity
        ground = np.stack([v[:, 0] - v[:, 2] * self.b / 2, v[:, 0] + v[:, 2] * self.b / 2], axis=1)
        return {"longitudinal": self.r * self.wheel_speeds(data) - ground, "lateral": v[:, 1]}

    def feedforward(self, data: mujoco.MjData, ref_dot) -> np.ndarray:
        """u_ff (N, 2) with diag(1, d) u_ff = R(phi + omega h / 2)^T r'(t): cancels the moving slot.
        The heading is taken half a physics step h ahead: MuJoCo's integrator moves the robot by h
        times each step's end velocity, so the world velocity it realises from body-frame (v, omega)
        is that of the heading h / 2 ahead of the current one (measured: at the orbit's 1 m/s and
        0.5 rad/s, the current heading leaves a 0.5 mm/s sideways bias, a 2 mm offset in the loop)."""
        h = float(self.model.opt.timestep)
        return hand_feedforward(self.heading(data) + self.yaw_rate(data) * h / 2, ref_dot, self.d)

    def place(self, data: mujoco.MjData, hand_xy, phi) -> None:
        """Stand the robots on the floor (rest height, upright) with their hand points at hand_xy
        (N, 2) and headings phi (N,); their chassis and wheels at rest."""
        phi = np.broadcast_to(np.asarray(phi, dtype=float), (self.n_agents,))
        hand_xy = np.asarray(hand_xy, dtype=float)
        q = self.qpos_root
        data.qpos[q] = hand_xy[:, 0] - self.d * np.cos(phi)
        data.qpos[q + 1] = hand_xy[:, 1] - self.d * np.sin(phi)
        data.qpos[q + 2] = rest_height()
        data.qpos[q + 3] = np.cos(phi / 2)
        data.qpos[q + 4] = 0.0
        data.qpos[q + 5] = 0.0
        data.qpos[q + 6] = np.sin(phi / 2)
        data.qvel[self.dof_root[:, None] + np.arange(6)] = 0.0
        data.qvel[self.dof_left] = 0.0
        data.qvel[self.dof_right] = 0.0

    def set_rolling(self, data: mujoco.MjData, u) -> None:
        """Set the velocities of steady rolling under the input u = (v, omega) (N, 2): the hand's
        body-frame velocity (v, d omega), the yaw rate omega_a that gives it with the tyres' side
        creep (:meth:`creep_compensation`), the axle's side slip -creep v omega_a, the wheels at
        (v -+ omega_a b / 2) / r_roll."""
        u = np.asarray(u, dtype=float).reshape(self.n_agents, 2)
        phi = self.heading(data)
        v = u[:, 0]
        om = self.creep_compensation(v, u[:, 1])
        lat = -self.creep * np.clip(v, -self.v_max, self.v_max) * om
        d = self.dof_root
        data.qvel[d] = v * np.cos(phi) - lat * np.sin(phi)
        data.qvel[d + 1] = v * np.sin(phi) + lat * np.cos(phi)
        data.qvel[d + 2] = 0.0
        data.qvel[d + 3] = 0.0  # angular velocity in the body frame: upright, so omega about z
        data.qvel[d + 4] = 0.0
        data.qvel[d + 5] = om
        data.qvel[self.dof_left] = (v - om * self.b / 2) / self.r_roll
        data.qvel[self.dof_right] = (v + om * self.b / 2) / self.r_roll

    # ---------------------------------------------------------------- inputs
    def wheel_setpoints(self, data: mujoco.MjData, u, w=None) -> np.ndarray:
        """Wheel speed setpoints (N, 2) = ((v - omega b/2) / r, (v + omega b/2) / r) for inputs
        u (N, 2) (+ w (N, 2)), omega saturated to +-omega_limit if set. MuJoCo clamps them to the
        motors' ctrlrange."""
        u = np.asarray(u, dtype=float).reshape(self.n_agents, 2)
        if w is not None:
            u = u + np.asarray(w, dtype=float).reshape(self.n_agents, 2)
        v, om = u[:, 0], u[:, 1]
        if self.omega_limit is not None:
            om = np.clip(om, -self.omega_limit, self.omega_limit)
        v, om = self.load_compensation(v, self.creep_compensation(v, om))
        return np.stack([(v - om * self.b / 2) / self.r_roll, (v + om * self.b / 2) / self.r_roll], axis=1)

    def creep_compensation(self, v, om):
        """The yaw rate that gives the hand the lateral velocity d omega the input asks for: the axle
        creeps sideways at -creep v omega_a, so the hand moves sideways at (d - creep v) omega_a and
        omega_a = d omega / (d - creep v) (v clipped to the wheels' top speed); omega itself unless
        ``compensate_creep``."""
        if not self.compensate_creep:
            return np.asarray(om, dtype=float)
        vc = np.clip(v, -self.v_max, self.v_max)
        return om * self.d / (self.d - self.creep * vc)

    def load_compensation(self, v, om):
        """(v, omega) setpoints that the proportional wheel servos reach in steady motion at (v, omega).
        Turning at omega with speed v the tyres hold the centripetal force M v omega at the axle, which
        is -x_c ahead of the centre of mass: a yaw moment -x_c M v omega that the wheels balance by
        opposite torques r (-x_c M v omega) / b each, and the servos droop by torque / kv: the yaw rate
        exceeds its setpoint by k_w v omega, k_w = 2 r^2 (-x_c) M / (b^2 kv). Along the heading the
        wheels push -M x_c omega^2 (the centre of mass's own centripetal term): v falls short by
        r^2 (-M x_c omega^2) / (2 kv)."""
        r, b, kv, M, xc = self.r_roll, self.b, self.kv, self.mass, self.x_com
        k_w = 2 * r * r * (-xc) * M / (b * b * kv)
        return v + r * r * (-M * xc * om * om) / (2 * kv), om * (1 - k_w * v)

    def apply(self, data: mujoco.MjData, u, w=None, rho1_exo=None) -> np.ndarray:
        """Write the wheel setpoints of :meth:`wheel_setpoints` into data.ctrl; returns them (N, 2)."""
        if rho1_exo is not None:
            raise ValueError("rho1_exo: the differential drive has no exogenous-rho1 mode")
        sp = self.wheel_setpoints(data, u, w=w)
        data.ctrl[self.act_left] = sp[:, 0]
        data.ctrl[self.act_right] = sp[:, 1]
        return sp


# ===================================================================== scenario
class DiffDriveOrbit(HandPointOrbit):
    """:class:`sim.robots.unicycle.HandPointOrbit` with wheeled robots. They start rolling at
    their slot's feedforward (v, omega), as a formation already under way would, so the run
    shows the controller, not the motors spinning up; the push defaults to ``PUSH_FORCE``."""

    def __init__(self, n_agents: int, push_force=PUSH_FORCE, tyre_friction: float | None = None, **kw):
        if tyre_friction is not None and not (np.isfinite(tyre_friction) and tyre_friction > 0):
            raise ValueError(f"tyre_friction: expected a sliding friction coefficient > 0, got {tyre_friction!r}")
        if kw.get("mode", "physical") != "physical":
            raise ValueError(f"mode: the differential drive runs only the physical mode, got {kw['mode']!r}")
        slot = kw.get("frame", "body") == "slot"
        super().__init__(n_agents, push_force=push_force, robot=ROBOT, interface=lambda model, n, mode,
                         omega_limit: DiffDriveInterface(model, n, mode=mode, omega_limit=omega_limit,
                                                         compensate_creep=slot), **kw)
        #: the tyres' sliding friction on the floor (None: the robot file's mu = 1): a low value is
        #: a slippery floor, on which the tyres cannot hold the orbit's centripetal force (wheel slip)
        self.tyre_friction = tyre_friction
        if tyre_friction is not None:
            m = self.model
            tyres = [m.geom(f"agent{i}/tyre_{s}").id for i in range(self.n) for s in ("left", "right")]
            m.geom_friction[tyres, 0] = float(tyre_friction)

    def events(self) -> dict:
        ev = super().events()
        if self.tyre_friction is not None:
            ev["tyre_friction"] = self.tyre_friction
        if self.frame == "slot":
            ev["certificate_covers"] = (
                f"the slot-frame hand-point model with the wheel servos' {self.lag:g} s lag, as certified "
                "(diffdrive_physical); the interface makes up for the servos' body-frame lag and load droop, "
                "the rolling radius and the tyres' side creep (measured); not the rest of the wheeled body's "
                "departures (their transients, side slip, skids), which `python -m sim.fidelity diffdrive` "
                "and not_covered.hand_velocity_model_error measure")
        else:
            ev["certificate_covers"] = (
                "the kinematic hand-point LPV model (MATH 7.1) with |rho1| <= 5, |rho1'| <= 5 (see the "
                "scheduling monitor); not the wheeled body's departures from it (servo lag and droop, "
                "tyre creep and side slip, torque limits), which `python -m sim.fidelity diffdrive` measures")
        return ev

    def reset(self, data, rng):
        super().reset(data, rng)
        _, rdot = orbit_slots(0.0, self.n, self.radius, self.omega)
        if self.frame == "slot":
            # the heading spread is about the steady heading, which trails the slot's tangent by
            # asin(Omega d / |r'|) (the axle rolls on a circle inside the hand's, d behind it), not
            # the tangent: there the hand-point feedforward would turn the robot at -Omega
            lag = np.arcsin(self.omega * self.iface.d / np.linalg.norm(rdot, axis=1))
            self.iface.place(data, self.iface.hand(data), self.iface.heading(data) - lag)
        self.iface.set_rolling(data, self.iface.feedforward(data, rdot))
        mujoco.mj_forward(self.model, data)
        self._torque = 0.0
        self._hv_prev = None

    def hand_velocity(self, data) -> np.ndarray:
        """World velocity (N, 2) of each hand point at data.time, consistent with the positions.
        MuJoCo's site velocity (``mj_objectVelocity``) after ``mj_step`` is that of the step's start,
        one physics step h stale; and its integrator moves the positions by h times each step's end
        velocity (p_k = p_(k-1) + h v_k), so v_k is the velocity of [t - h, t], h / 2 behind t. At
        the orbit's 1 m/s turning at 0.5 rad/s each costs Omega v h (1, 0.5 mm/s) sideways, a bias
        the controller answers with an offset of 2 mm per mm/s. Here: v_k from qvel
        (:meth:`_hand_velocity_now`), extrapolated by h / 2 with the last step's change,
        1.5 v_k - 0.5 v_(k-1) (v_(k-1) kept by :meth:`physics_substep`)."""
        v = self._hand_velocity_now(data)
        prev = getattr(self, "_hv_prev", None)
        if prev is not None and abs(prev[0] + self.model.opt.timestep - data.time) < 1e-9:
            v = 1.5 * v - 0.5 * prev[1]
        return v

    def _hand_velocity_now(self, data) -> np.ndarray:
        """World velocity (N, 2) of each hand point from qvel: the axle's velocity plus R (omega x s),
        s = (d, 0, 0), omega the body-frame angular velocity."""
        iface = self.iface
        R = _rotmats(iface._quat(data))
        lin, w_body = data.qvel[iface._i_lin], data.qvel[iface._i_ang]
        d = iface.d
        ws = np.zeros_like(lin)  # omega x (d, 0, 0) = (0, d omega_z, -d omega_y)
        ws[:, 1], ws[:, 2] = d * w_body[:, 2], -d * w_body[:, 1]
        return (lin + np.einsum("nij,nj->ni", R, ws))[:, :2]

    def uncovered(self) -> dict:
        out = super().uncovered()
        if "hand_velocity_model_error" in out:
            out["hand_velocity_model_error"]["what"] = (
                f"the hand's slot-frame velocity one control period ahead against the plant's first-order lag "
                f"({self.lag:g} s), the push counted as push_w's w: what the interface's compensations leave "
                "(the transients of the tyres' side creep and of the servos' droop, the push's onset while the "
                "servos build their holding torque, side slip); model error, not covered")
        return out

    def push_lag_target(self, data, t0: float) -> np.ndarray:
        """The push as the network twin takes it (:func:`push_w`, quasi-static: the wheel servos
        hold it with speed errors), the body-frame (w1, d w2) turned into the slot frame."""
        from .unicycle import slot_frame

        i, m = self.push_agent, self.model
        p = f"agent{i}/"
        phi = float(self.iface.heading(data)[i])
        c, s = np.cos(phi), np.sin(phi)
        F = self.push_force
        f_long, f_lat = c * F[0] + s * F[1], -s * F[0] + c * F[1]
        r, b, kv = self.iface.r, self.iface.b, self.iface.kv
        x_c = float(m.body(p + "base").ipos[0])
        wb = np.array([f_long * r * r / (2 * kv), self.iface.d * 2 * r * r * x_c * f_lat / (b * b * kv)])
        a = phi - float(slot_frame(t0, self.n, self.omega)[i])
        ca, sa = np.cos(a), np.sin(a)
        return np.array([ca * wb[0] - sa * wb[1], sa * wb[0] + ca * wb[1]])

    def lag_frame_correction(self, data) -> np.ndarray:
        """The wheel servos lag (v, omega), the body-frame hand velocity b = (v, d omega), not the
        world-frame one the plant's lag models: d/dt R(phi) b = R(phi) b' + omega R(phi) J b. The
        rotation term omega R J b is cancelled through the command, h_c = h - T omega R(phi) J b,
        so the world hand velocity obeys p_h'' = (h - p_h') / T as in the plant."""
        if self.lag is None:
            return np.zeros((self.n, 2))
        bv = self.iface.body_velocity(data)
        v, om = bv[:, 0], bv[:, 2]
        phi = self.iface.heading(data)
        c, s = np.cos(phi), np.sin(phi)
        jb = np.stack([-self.iface.d * om, v], axis=1)  # J b, body frame
        world = np.stack([c * jb[:, 0] - s * jb[:, 1], s * jb[:, 0] + c * jb[:, 1]], axis=1)
        return -self.lag * om[:, None] * world

    def actuator_time_constant(self) -> float:
        """J_eff / kv of the wheel servos for straight motion (each wheel: its own and its rotor's
        inertia and half the robot's mass at radius r), from this scene's model."""
        m = self.model
        p = "agent0/"
        wheel = m.body(p + "wheel_left")
        jnt = m.joint(p + "wheel_left")
        M = float(m.body_subtreemass[m.body(p + "base").id])
        J = float(wheel.inertia[1]) + float(m.dof_armature[jnt.dofadr[0]]) + M * self.iface.r ** 2 / 2
        return J / float(m.actuator(p + "motor_left").gainprm[0])

    def physics_substep(self, data, t):
        super().physics_substep(data, t)
        self._hv_prev = (float(data.time), self._hand_velocity_now(data))
        # the torque the wheel servos demand, kv (setpoint - wheel speed), over their limit: > 1 is
        # saturation (MuJoCo clips it), where the applied input is no longer the controller's
        m = self.model
        kv = m.actuator_gainprm[self._motors, 0]
        dem = np.abs(kv * (data.ctrl[self._motors] - data.qvel[self._motor_dofs])) / self.iface.torque_limit
        self._torque = max(getattr(self, "_torque", 0.0), float(dem.max()))

    def demand(self) -> float:
        d, self._torque = max(super().demand(), getattr(self, "_torque", 0.0)), 0.0
        return d

    @functools.cached_property
    def _motors(self):
        """(2 N,) the wheel motors' actuator ids (left, right per agent; found once, read only)."""
        m = self.model
        ids = np.array([m.actuator(f"agent{i}/motor_{s}").id for i in range(self.n) for s in ("left", "right")])
        ids.setflags(write=False)
        return ids

    @functools.cached_property
    def _motor_dofs(self):
        """(2 N,) the dof each wheel motor drives (read only)."""
        m = self.model
        dofs = np.array([m.jnt_dofadr[m.actuator_trnid[a, 0]] for a in self._motors])
        dofs.setflags(write=False)
        return dofs


# ===================================================================== network twin
def push_w(traj, model, plant):
    """w(t) (N, nw) equivalent to the push: a world force F at the chassis's centre of mass
    (x_c along the heading from the axle) of a robot whose wheel servos have gain kv. Quasi-
    statically (servo time constant << push) the motors hold the force with wheel-speed errors:
    - along the heading, F_long = 2 kv dv / r^2, so w1 = dv = F_long r^2 / (2 kv);
    - the moment x_c F_lat about the axle is held by opposite wheel forces, so the yaw rate
      changes by w2 = 2 r^2 x_c F_lat / (b^2 kv);
    - the side force F_lat itself is held by tyre friction (no side slip) while it stays below
      mu N; beyond that the robot skids and no w describes it (the fidelity report measures
      the side slip)."""
    ev = traj.events
    i = ev["push_agent"]
    t0, t1 = ev["push_window"]
    F = np.asarray(ev["push_force_N"], dtype=float)
    p = f"agent{i}/"
    r = float(model.geom(p + "tyre_left").size[0])
    b = float(model.body(p + "wheel_left").pos[1] - model.body(p + "wheel_right").pos[1])
    kv = float(model.actuator(p + "motor_left").gainprm[0])
    x_c = float(model.body(p + "base").ipos[0])
    qa = model.joint(p + "root").qposadr[0]
    phi_t = _yaw(traj.qpos[:, qa + 3:qa + 7])
    N = traj.n_agents

    def w(t):
        out = np.zeros((N, plant.nw))
        if t0 <= t < t1:
            phi = np.interp(t, traj.t, np.unwrap(phi_t))
            c, s = np.cos(phi), np.sin(phi)
            f_long, f_lat = c * F[0] + s * F[1], -s * F[0] + c * F[1]
            out[i] = [f_long * r * r / (2 * kv), 2 * r * r * x_c * f_lat / (b * b * kv)]
        return out

    return w


def orbit_schedule(omega: float):
    """The network twin's schedule: rho1 = omega, the orbit rate (the yaw rate every agent turns
    at in the formation, the operating point), rho2 = |cos 5t| as in the physics. The physics
    schedules each agent on its own measured yaw rate instead; near consensus they differ by the
    feedback's share of omega_i (``sim.compare`` reports the largest rho difference), and the
    hand-point dynamics by (omega_i - omega) J x, second order in the error."""
    paper = lpvctrl.signals.paper_unicycle()

    def fn(t):
        t = np.asarray(t, dtype=float)
        return np.stack([np.full(t.shape, omega), paper.fn(t)[..., 1]], axis=-1)

    def dfn(t):
        t = np.asarray(t, dtype=float)
        return np.stack([np.zeros(t.shape), paper.dfn(t)[..., 1]], axis=-1)

    return lpvctrl.signals.schedule_from_functions(
        fn, dfn, ("rho1", "rho2"), f"rho1 = {omega:.4g} (orbit rate), rho2 = |cos 5t|")


def anchors(n: int) -> np.ndarray:
    """(n, 3): parked on the floor on the orbit circle, so that no two robots overlap before a
    scenario places them (a free joint's qpos is world-absolute, the anchor is only qpos0)."""
    radius = max(2.0, 0.45 * n / (2 * np.pi))
    ang = 2 * np.pi * np.arange(n) / n
    a = np.zeros((n, 3))
    a[:, 0], a[:, 1] = radius * np.cos(ang), radius * np.sin(ang)
    return a


# ===================================================================== fidelity
class _Rig:
    """One robot on the floor, no yaw-rate saturation (the rig probes the body, not the limiter)."""

    def __init__(self):
        self.scene = build_scene(ROBOT, 1)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.iface = DiffDriveInterface(self.model, 1, omega_limit=None)
        self.h = self.model.opt.timestep

    def start(self, u0=(0.0, 0.0), settle: float = 0.2) -> None:
        """Stand still for ``settle`` s (the contacts reach their static penetration), then put the
        hand point at the origin, heading 0, rolling without slip at u0."""
        mujoco.mj_resetData(self.model, self.data)
        self.iface.place(self.data, np.zeros((1, 2)), 0.0)
        self.data.ctrl[:] = 0.0
        for _ in range(int(round(settle / self.h))):
            mujoco.mj_step(self.model, self.data)
        q = self.iface.qpos_root[0]
        self.data.qpos[q:q + 2] -= self.iface.hand(self.data)[0]
        self.data.qvel[:] = 0.0
        self.iface.set_rolling(self.data, np.asarray(u0, dtype=float)[None, :])
        mujoco.mj_forward(self.model, self.data)

    def steady(self, u, settle: float = 1.0, average: float = 0.5) -> np.ndarray:
        """Mean (v, v_lat, yaw rate) after ``settle`` s of constant input u from rolling at u."""
        self.start(u)
        self.iface.apply(self.data, np.asarray(u)[None, :])
        for _ in range(int(round(settle / self.h))):
            mujoco.mj_step(self.model, self.data)
        acc = np.zeros(3)
        n = int(round(average / self.h))
        for _ in range(n):
            mujoco.mj_step(self.model, self.data)
            acc += self.iface.body_velocity(self.data)[0]
        return acc / n


def input_map_table(plant, rhos, v0: float = 0.5, dv: float = 0.05, dw: float = 0.25) -> list[dict]:
    """The wheeled body's steady-state input map against the LPV model at u = (v0, rho1).

    At steady motion the hand point moves with body-frame velocity (v, v_lat + d omega) and the
    frame turns at omega, so x' = A(omega) x + [v; v_lat + d omega] with the *achieved*
    (v, v_lat, omega). Their central-difference Jacobian J against the commanded (v, omega) gives
    the effective B_eff = [[J_v], [J_lat + d J_omega]] (LPV: B = diag(1, d)) and the achieved yaw
    rate gives A(omega_achieved) (LPV: A(rho1)); relative errors as for the unicycle (A against
    max(|A|, |B|), since A(0) = 0). Also the achieved/commanded ratios and the side-slip speed."""
    rig = _Rig()
    d = rig.iface.d
    rows = []
    for rho in rhos:
        u0 = np.array([v0, rho])
        base = rig.steady(u0)
        cols = []
        for k, eps in ((0, dv), (1, dw)):
            du = np.zeros(2)
            du[k] = eps
            cols.append((rig.steady(u0 + du) - rig.steady(u0 - du)) / (2 * eps))
        J = np.stack(cols, axis=1)  # rows (v, v_lat, omega), cols (v_cmd, omega_cmd)
        B_eff = np.stack([J[0], J[1] + d * J[2]])
        A_ref = plant.part("A_a1", [rho, 0.5])
        B_ref = plant.part("B_a2", [rho, 0.5])
        A_eff = plant.part("A_a1", [base[2], 0.5])
        scale = max(np.linalg.norm(A_ref), np.linalg.norm(B_ref))
        rows.append({"rho1": float(rho), "A_rel": float(np.linalg.norm(A_eff - A_ref) / scale),
                     "B_rel": float(np.linalg.norm(B_eff - B_ref) / np.linalg.norm(B_ref)),
                     "B_eff": B_eff.tolist(), "v_achieved": float(base[0]),
                     "omega_achieved": float(base[2]), "side_slip_mps": float(base[1])})
    return rows


def trajectory_errors(plant, amplitudes, seconds: float = 4.0) -> list[dict]:
    """Same input u(t) = amp * shape(t) (v peak 1 m/s, omega peak 2 rad/s per unit amp) through
    the wheeled body and through (1) the quasi-LPV model with rho1 = u2 (the commanded input),
    (2) the frozen model at rho1 = 0 and (3) the quasi-LPV model driven by the wheel odometry
    (v, omega) from the measured wheel speeds: (1) - (3) is the motors' share (lag, droop, torque
    limit), (3) the slip's. Relative errors max|x_mj - x_model| / max|x_model - x0| of the motion
    from x(0) = 0 (the unicycle's measure), plus the slip, side slip, motor-torque saturation and
    the peak measured yaw rate over the run."""
    rig = _Rig()
    m, dat, iface = rig.model, rig.data, rig.iface
    h = rig.h
    steps = int(round(seconds / h))
    t = np.arange(steps) * h
    shape = input_sequence(t, 2) * np.array([1.0, 2.0])
    Bm = plant.part("B_a2", [0.0, 0.5])
    A0 = plant.part("A_a1", [0.0, 0.5])
    out = []
    for amp in amplitudes:
        u = amp * shape
        rig.start(u[0])
        x_mj = np.zeros((steps + 1, 2))
        x_q = np.zeros((steps + 1, 2))
        x_o = np.zeros((steps + 1, 2))
        x_mj[0] = x_q[0] = x_o[0] = iface.state(dat)[0]
        slip_long = slip_lat = sat = rho_max = 0.0
        slip_sq = 0.0
        speed_sq = 0.0
        for k in range(steps):
            iface.apply(dat, u[k][None, :])
            odo0 = iface.odometry(dat)[0]
            mujoco.mj_step(m, dat)
            odo = 0.5 * (odo0 + iface.odometry(dat)[0])
            x_mj[k + 1] = iface.state(dat)[0]
            x_q[k + 1] = rotation_zoh_step(plant.part("A_a1", [u[k, 1], 0.5]), Bm, x_q[k], u[k], h)
            x_o[k + 1] = rotation_zoh_step(plant.part("A_a1", [odo[1], 0.5]), Bm, x_o[k], odo, h)
            bv = iface.body_velocity(dat)
            s = iface.slip(dat, bv)
            slip_long = max(slip_long, float(np.max(np.abs(s["longitudinal"]))))
            slip_lat = max(slip_lat, float(np.max(np.abs(s["lateral"]))))
            slip_sq += float(np.sum(s["longitudinal"] ** 2)) / 2
            speed_sq += float(np.sum((iface.r * iface.wheel_speeds(dat)) ** 2)) / 2
            sat = max(sat, float(np.max(np.abs(dat.actuator_force[[iface.act_left[0], iface.act_right[0]]])))
                      / iface.torque_limit)
            rho_max = max(rho_max, float(abs(bv[0, 2])))  # the measured yaw rate
        x_f = lpv_zoh_sim(A0, Bm, u, h, x0=x_mj[0])
        dm, dq, df, do = x_mj - x_mj[0], x_q - x_mj[0], x_f - x_mj[0], x_o - x_mj[0]
        scale = max(np.max(np.abs(dq)), 1e-300)
        out.append({"amplitude": float(amp),
                    "rel_error_quasi_lpv": float(np.max(np.abs(dm - dq)) / scale),
                    "rel_error_frozen_rho1_0": float(np.max(np.abs(dm - df)) / scale),
                    "rel_error_odometry_lpv": float(np.max(np.abs(dm - do)) / max(np.max(np.abs(do)), 1e-300)),
                    "max_longitudinal_slip_mps": slip_long, "max_side_slip_mps": slip_lat,
                    "rms_slip_ratio": float(np.sqrt(slip_sq / max(speed_sq, 1e-300))),
                    "max_motor_torque_fraction": sat, "max_abs_yaw_rate": rho_max})
    return out


def step_response(rig: _Rig, kind: str, size: float, v0: float = 0.0, seconds: float = 0.4) -> dict:
    """Wheel-servo step on the floor: after 0.2 s rolling straight at v0 (m/s), the setpoints of
    both wheels step by ``size`` rad/s (``kind="forward"``: same sign; ``"turn"``: opposite signs).
    Returns the 63.2 % and 95 % times of the achieved wheel-speed step (mean of the two wheels'
    magnitude) and of the body's response (v or yaw rate), and whether the motors saturated."""
    rig.start((v0, 0.0))
    iface, m, d = rig.iface, rig.model, rig.data
    w0 = v0 / iface.r
    sign = np.array([1.0, 1.0]) if kind == "forward" else np.array([-1.0, 1.0])
    d.ctrl[iface.act_left[0]], d.ctrl[iface.act_right[0]] = w0, w0
    for _ in range(int(round(0.2 / rig.h))):  # settle rolling at the initial setpoint
        mujoco.mj_step(m, d)
    w_base = float(np.mean(sign * iface.wheel_speeds(d)[0]))
    bv = iface.body_velocity(d)[0]
    body_base = bv[0] if kind == "forward" else bv[2]
    d.ctrl[iface.act_left[0]], d.ctrl[iface.act_right[0]] = w0 + sign * size
    steps = int(round(seconds / rig.h))
    t = (np.arange(steps) + 1) * rig.h
    wheel = np.zeros(steps)
    body = np.zeros(steps)
    sat = 0.0
    for k in range(steps):
        mujoco.mj_step(m, d)
        wheel[k] = float(np.mean(sign * iface.wheel_speeds(d)[0])) - w_base
        bv = iface.body_velocity(d)[0]
        body[k] = (bv[0] if kind == "forward" else bv[2]) - body_base
        sat = max(sat, float(np.max(np.abs(d.actuator_force[[iface.act_left[0], iface.act_right[0]]])))
                  / iface.torque_limit)

    def crossing(y, frac):
        final = y[-1]
        idx = np.flatnonzero(np.abs(y) >= frac * abs(final))
        return float(t[idx[0]]) if idx.size else float("nan")

    ideal_body = size * iface.r if kind == "forward" else 2 * size * iface.r / iface.b
    return {"kind": kind, "step_rad_s": float(size), "v0_mps": float(v0),
            "wheel_t63_s": crossing(wheel, 1 - np.exp(-1)), "wheel_t95_s": crossing(wheel, 0.95),
            "body_t63_s": crossing(body, 1 - np.exp(-1)), "body_t95_s": crossing(body, 0.95),
            "wheel_final_rad_s": float(wheel[-1]), "body_final": float(body[-1]),
            "body_final_ideal": float(ideal_body), "saturated": bool(sat >= 1 - 1e-9)}


def servo_time_constant_theory(rig: _Rig) -> float:
    """J_eff / kv for straight motion: each wheel carries its own and its rotor's inertia plus half
    the robot's mass at radius r (rolling without slip), J_eff = J_w + armature + M r^2 / 2."""
    m = rig.model
    wheel = m.body("agent0/wheel_left")
    jnt = m.joint("agent0/wheel_left")
    M = float(m.body_subtreemass[m.body("agent0/base").id])
    J = float(wheel.inertia[1]) + float(m.dof_armature[jnt.dofadr[0]]) + M * rig.iface.r ** 2 / 2
    return J / rig.iface.kv


#: trajectory-error target for inputs inside the operating range (amp <= 1: v <= 1 m/s,
#: omega <= 2 rad/s, where the orbit runs at v = 1 m/s, omega = 0.5 rad/s)
TRAJECTORY_TARGET = 0.05


def fidelity_report(plant, quick: bool = False) -> dict:
    """Input map over rho1, trajectory errors against amplitude (with slip), servo step responses."""
    amps = np.logspace(-3, 1, 5 if quick else 9)
    rhos = np.linspace(-5.0, 5.0, 3 if quick else 11)
    tab = input_map_table(plant, rhos)
    traj = trajectory_errors(plant, amps, seconds=1.0 if quick else 4.0)
    rig = _Rig()
    steps = [step_response(rig, "forward", 1.0, v0=0.5), step_response(rig, "turn", 1.0, v0=0.5),
             step_response(rig, "forward", 20.0), step_response(rig, "turn", 8.0)]
    inside = [row for row in traj if row["amplitude"] <= 1.0 + 1e-12]
    worst_in = max(row["rel_error_quasi_lpv"] for row in inside)
    summary = {
        "worst_rel_error_quasi_lpv_amp_le_1": worst_in,
        "worst_B_rel_input_map": max(r["B_rel"] for r in tab),
        "worst_A_rel_input_map": max(r["A_rel"] for r in tab),
        "max_rms_slip_ratio_amp_le_1": max(row["rms_slip_ratio"] for row in inside),
        "max_side_slip_mps_amp_le_1": max(row["max_side_slip_mps"] for row in inside),
        "servo_t63_s": steps[0]["wheel_t63_s"], "servo_t63_theory_s": servo_time_constant_theory(rig),
        "target": TRAJECTORY_TARGET, "meets_target": bool(worst_in < TRAJECTORY_TARGET),
    }
    return {"linearisation": tab, "trajectory": traj, "actuator_steps": steps, "summary": summary,
            "geometry": {"wheel_radius_m": rig.iface.r, "track_m": rig.iface.b,
                         "hand_offset_m": rig.iface.d, "motor_kv_Nms": rig.iface.kv,
                         "motor_torque_limit_Nm": rig.iface.torque_limit,
                         "mass_kg": float(rig.model.body_subtreemass[rig.iface.body[0]])}}


def fidelity_plot(rep: dict, ax_lin, ax_traj) -> None:
    """(a) the steady-state input map's A and B errors over rho1; (b) trajectory errors of the
    three model variants and the RMS slip ratio against amplitude."""
    tab = rep["linearisation"]
    r = [x["rho1"] for x in tab]
    ax_lin.semilogy(r, [max(x["A_rel"], 1e-17) for x in tab], "o-", label="A(omega achieved)")
    ax_lin.semilogy(r, [max(x["B_rel"], 1e-17) for x in tab], "s--", label="B_eff (steady state)")
    ax_lin.set_xlabel("rho1 (commanded yaw rate, rad/s), v = 0.5 m/s")
    tr = rep["trajectory"]
    a = [x["amplitude"] for x in tr]
    ax_traj.loglog(a, [x["rel_error_quasi_lpv"] for x in tr], "o-", label="quasi-LPV, commanded u")
    ax_traj.loglog(a, [x["rel_error_odometry_lpv"] for x in tr], "^-", label="quasi-LPV, wheel odometry")
    ax_traj.loglog(a, [x["rel_error_frozen_rho1_0"] for x in tr], "s--", label="frozen rho1 = 0")
    ax_traj.loglog(a, [max(x["rms_slip_ratio"], 1e-17) for x in tr], "k:", label="RMS slip ratio")
    ax_traj.set_xlabel("input amplitude (x 1 m/s, x 2 rad/s)")


# ===================================================================== registration
def physical_network_inputs(traj, model, plant):
    """The network twin on the physical (slot-frame) plant: rho = Omega, constant, and the push
    as w in the slot frame. :func:`push_w` gives the quasi-static (v, omega) disturbance in the
    body frame; it enters the lag's input like u, so its slot-frame image is
    diag(1, 1/d) R(psi - phi) diag(1, d) w_body."""
    omega = float(traj.events["orbit_rate"])
    wb = push_w(traj, model, lpvctrl.load_plant("unicycle"))
    i = traj.events["push_agent"]
    qa = model.joint(f"agent{i}/root").qposadr[0]
    phi_t = np.unwrap(_yaw(traj.qpos[:, qa + 3:qa + 7]))
    d = HAND_OFFSET
    N = traj.n_agents
    from .unicycle import slot_frame

    def w(t):
        out = np.zeros((N, plant.nw))
        b = wb(t)
        if np.any(b[i]):
            phi = np.interp(t, traj.t, phi_t)
            a = slot_frame(t, N, omega)[i] - phi
            c, s_ = np.cos(a), np.sin(a)
            v = np.array([b[i, 0], d * b[i, 1]])
            vs = np.array([c * v[0] + s_ * v[1], -s_ * v[0] + c * v[1]])  # R(psi - phi)^T ... of a body vector
            out[i] = [vs[0], vs[1] / d]
        return out

    sched = lpvctrl.signals.schedule_from_functions(
        lambda t: np.full(np.shape(np.asarray(t, float)) + (1,), omega),
        lambda t: np.zeros(np.shape(np.asarray(t, float)) + (1,)), ("Omega",), f"Omega = {omega:.4g} (orbit rate)")
    return sched, w


class DiffDrive(Robot):
    """Differential-drive robots with real wheels on the arena's collision floor
    (``models/diffdrive/floor.xml``, the obstacle arena plus a contact plane)."""

    name = NAME
    plant = "unicycle"
    scenario_axes = ("push_force", "push_start", "push_duration", "push_agent", "mode", "omega_rate_limit",
                     "tyre_friction")
    #: the plant the physical controller is designed and certified for (its [design] table: the hold):
    #: the slot-frame hand-point model with the wheel servos' lag (15 ms)
    physical_plant = "diffdrive_physical"
    #: sim.compare (and the demo) replay the physical controller's run on its physical plant
    compare_physical = True
    #: the demo's stress scenario: a push that skids the tyres and saturates the motors
    stress = {"push_force": (0.0, 40.0)}
    #: a second stress scenario of its own: a slippery floor (tyre friction 0.05, no push), on which
    #: the tyres cannot hold the orbit's centripetal force (mu N = 1.07 N < M v omega = 1.45 N) and
    #: the robots skid outward; it leaves the envelope through the torque the servos then demand
    #: (``run_scenario(robot, ctrl, plant=plant, **robot.more_stress["slip"])``; the demo runs only
    #: ``stress``)
    more_stress = {"slip": {"tyre_friction": 0.05, "push_force": (0.0, 0.0)}}
    robot_file = ROBOT_FILE
    env_file = "diffdrive/floor.xml"
    defaults = {"agents": 5, "seconds": 12.0, "render_seconds": 12.0, "compare_seconds": 10.0,
                "demo_cases": [(5, 12.0)], "video": "diffdrive_orbit"}
    render_lift = 0.1
    render_edge_width = 0.012

    def anchors(self, n):
        return anchors(n)

    def interface(self, model, n_agents, plant=None, **kw):
        if plant is not None and plant.name == self.physical_plant:
            kw.setdefault("compensate_creep", True)  # the slot-frame plant: the hand's velocity exact
        return DiffDriveInterface(model, n_agents, **kw)

    def scenario(self, n_agents, plant, **kw):
        if plant is not None and plant.name == self.physical_plant:
            from .unicycle import plant_lag

            kw.setdefault("frame", "slot")
            kw.setdefault("omega_limit", None)  # the motors' own torque limit is the limit (actuator_demand)
            kw.setdefault("lag", plant_lag(plant))
            # a formation already under way, within 2 cm of its slots: from the hand-point robot's
            # 15 cm the controller's start-up demands 4.9 times the motors' torque limit (outside)
            kw.setdefault("init_error", 0.02)
            # under way, each heading is the steady one (the heading follows the hand within ~d / v =
            # 0.1 s): a heading off by 0.2 rad rolls at a yaw rate 2 rad/s off the orbit's, and the
            # start then demands up to 1.3 times the torque limit (measured)
            kw.setdefault("heading_error", 0.0)
        return DiffDriveOrbit(n_agents, **kw)

    def disturbance_start(self, events):
        return float(events["push_window"][0])

    def input_limits(self, agents):
        """|v| <= r w_max and |omega| <= min(2 r w_max / b, the yaw-rate limit) from the wheel
        motors' speed range w_max (rad/s): each alone at full speed (both together share it)."""
        i = agents.iface
        w_max = float(np.max(np.abs(agents.model.actuator_ctrlrange[i.act_left[0]])))
        om = 2 * i.r * w_max / i.b
        if i.omega_limit is not None:
            om = min(om, float(i.omega_limit))
        return np.array([i.r * w_max, om])

    def network_inputs(self, traj, model, plant):
        if plant.name == self.physical_plant:
            return physical_network_inputs(traj, model, plant)
        return orbit_schedule(float(traj.events["orbit_rate"])), push_w(traj, model, plant)

    def fidelity_report(self, plant, quick=False):
        return fidelity_report(plant, quick)

    def fidelity_plot(self, rep, ax_lin, ax_traj):
        fidelity_plot(rep, ax_lin, ax_traj)

    def camera(self, traj):
        return orbit_camera(traj)


#: the registered diffdrive (what its scenarios and rigs build their scenes of)
ROBOT = register(DiffDrive())
