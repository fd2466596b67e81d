"""LPV interface of the kinematic unicycle (MATH §7.1).

LPV state: the hand point p_h (site ``hand``, d = 0.1 m ahead of the axle) resolved in the body
frame, relative to a reference r_i(t) (the obstacle centre, or agent i's slot on the orbit):
    x_i = R(phi_i)^T (p_h,i - r_i(t))                                     (N, 2), metres
It obeys x_i' = [[0, w_i], [-w_i, 0]] x_i + diag(1, d) [v_i; w_i] - R^T r_i'(t) exactly.

Two modes on the same model (three velocity servos per agent):
- ``"physical"`` (realization a, quasi-LPV): u = (v, omega) -> servo setpoints
  (v cos phi, v sin phi, omega); rho1 = the measured yaw rate, monitored against |rho1| <= 5 and
  |rho1'| <= 5 (and omega optionally saturated to the box).
- ``"exogenous"`` (realization b, paper-faithful): the heading follows phi_ref' = rho1(t) given
  from outside, and the slides move the hand point holonomically with body-frame velocity
  diag(1, d) u, so x obeys the LPV model exactly with rho1 exogenous.
rho2 is artificial (it only schedules the delay) and always exogenous.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

__all__ = ["HAND_OFFSET", "UnicycleInterface", "SchedulingMonitor", "orbit_slots"]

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


def _rotT(phi: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """R(phi)^T vec for phi (N,), vec (N, 2)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * vec[:, 0] + s * vec[:, 1], -s * vec[:, 0] + c * vec[:, 1]], axis=1)


def _rot(phi: np.ndarray, vec: np.ndarray) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * vec[:, 0] - s * vec[:, 1], s * vec[:, 0] + c * vec[:, 1]], axis=1)


@dataclass
class SchedulingMonitor:
    """Counts control periods in which a measured scheduling parameter leaves the design box
    [lower, upper] or its rate bound |rho'| <= rate (unicycle rho1: [-5, 5] and 5, MATH §6.2).
    """

    lower: float = -5.0
    upper: float = 5.0
    rate: float = 5.0
    samples: int = 0
    out_of_box: int = 0
    over_rate: int = 0
    max_abs: float = 0.0
    min_seen: float = float("inf")
    max_seen: float = float("-inf")
    max_rate: float = 0.0
    _last: np.ndarray | None = field(default=None, repr=False)

    def update(self, rho: np.ndarray, dt: float) -> None:
        """rho: (N,) this period's measured values; dt: the control period (s)."""
        rho = np.asarray(rho, dtype=float)
        self.samples += 1
        lo, hi = float(rho.min()), float(rho.max())
        self.min_seen, self.max_seen = min(self.min_seen, lo), max(self.max_seen, hi)
        self.max_abs = max(self.max_abs, abs(lo), abs(hi))
        if lo < self.lower - 1e-9 or hi > self.upper + 1e-9:
            self.out_of_box += 1
        if self._last is not None:
            r = float(np.max(np.abs(rho - self._last))) / dt
            self.max_rate = max(self.max_rate, r)
            if r > self.rate + 1e-9:
                self.over_rate += 1
        self._last = rho.copy()

    def report(self) -> dict:
        n = max(self.samples, 1)
        return {
            "box": [self.lower, self.upper], "rate_bound": self.rate, "samples": self.samples,
            "min": self.min_seen, "max": self.max_seen, "max_abs": self.max_abs,
            "max_abs_rate": self.max_rate,
            "fraction_out_of_box": self.out_of_box / n, "fraction_over_rate": self.over_rate / n,
            "ok": self.out_of_box == 0 and self.over_rate == 0,
        }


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
        offs = np.array([model.site_pos[s][0] for s in self.site_hand])
        if not np.allclose(offs, self.d):
            raise ValueError(f"model: the hand site must be d = {self.d} m ahead of the axle, got {offs}")

    # ---------------------------------------------------------------- state
    def heading(self, data: mujoco.MjData) -> np.ndarray:
        """phi (N,), rad."""
        return data.qpos[self.qpos_phi].copy()

    def hand(self, data: mujoco.MjData) -> np.ndarray:
        """Hand-point positions p_h (N, 2), world frame (needs mj_kinematics/mj_forward/mj_step)."""
        return data.site_xpos[self.site_hand, :2].copy()

    def state(self, data: mujoco.MjData, ref=None) -> np.ndarray:
        """LPV state x = R(phi)^T (p_h - ref): (N, 2); ref (N, 2) or None (the origin)."""
        p = self.hand(data)
        if ref is not None:
            p = p - np.asarray(ref, dtype=float)
        return _rotT(self.heading(data), p)

    def yaw_rate(self, data: mujoco.MjData) -> np.ndarray:
        """Measured yaw rate (N,), rad/s: the scheduling parameter rho1 in the physical mode."""
        return data.qvel[self.dof_phi].copy()

    def feedforward(self, data: mujoco.MjData, ref_dot) -> np.ndarray:
        """u_ff (N, 2) with diag(1, d) u_ff = R(phi)^T r'(t): cancels the moving slot exactly."""
        b = _rotT(self.heading(data), np.asarray(ref_dot, dtype=float))
        return np.stack([b[:, 0], b[:, 1] / self.d], axis=1)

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
            return np.stack([v * np.cos(phi), v * np.sin(phi), om], axis=1)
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
        data.ctrl[self.act_x] = sp[:, 0]
        data.ctrl[self.act_y] = sp[:, 1]
        data.ctrl[self.act_phi] = sp[:, 2]
        return sp

    def set_velocity(self, data: mujoco.MjData, setpoints) -> None:
        """Write setpoints (N, 3) straight into qvel (the ideal-servo limit)."""
        sp = np.asarray(setpoints, dtype=float)
        data.qvel[self.dof_x] = sp[:, 0]
        data.qvel[self.dof_y] = sp[:, 1]
        data.qvel[self.dof_phi] = sp[:, 2]
