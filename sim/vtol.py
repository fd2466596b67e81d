"""LPV interface of the planar VTOL helicopter (MATH §7.2).

MuJoCo state -> LPV state, in the model's units (ft/s, degrees):
    x1 = S (xdot - U0),  x2 = -S zdot (down positive),  x3 = S thetadot,  x4 = S theta,
with S = 3.28084 ft/m for velocities and 57.2958 deg/rad for angles. The scheduling parameter
comes from the physics: rho = 0.0091 (V - 60) with V the measured airspeed in knots, clipped to
the plant's box. Inputs u = (collective, cyclic) stay in LPV units.

Forces (mode ``"physics"``, MATH §7.2 step 4): rotor thrust T = m g along body-up, aerodynamic
body forces from the stability and control derivatives of A(rho), B(rho) converted to SI, the
residuals r1..r3 of the theta column, applied through ``qfrc_applied``; gravity from MuJoCo.
Mode ``"emulation"`` (step 6 iii) applies the LPV accelerations directly.

Disturbances w (N, 5) in LPV units: w1..w3 become forces m w1, m w2 (down), Iyy w3; w4 (acts on
theta' = q in the model) cannot be realised by a force and must be zero; w5 is sensor noise on y.
Gusts are wind velocities (W_x, W_z) of the air mass (m/s), entering through the airspeed.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

__all__ = [
    "FT_PER_M", "DEG_PER_RAD", "MPS_PER_KNOT", "S_DIAG", "airspeed_to_rho", "rho_to_airspeed",
    "VtolDerivatives", "VtolInterface",
]

FT_PER_M = 3.28084
DEG_PER_RAD = 180.0 / np.pi
MPS_PER_KNOT = 0.514444
#: x_LPV = S x_SI for x_SI = (u m/s, w m/s, q rad/s, theta rad)
S_DIAG = np.array([FT_PER_M, FT_PER_M, DEG_PER_RAD, DEG_PER_RAD])
RHO_PER_KNOT = 0.0091
V_MIN_KNOTS = 60.0


def airspeed_to_rho(v_mps):
    """rho = 0.0091 (V - 60) with V in knots; v_mps in m/s (any shape)."""
    return RHO_PER_KNOT * (np.asarray(v_mps, dtype=float) / MPS_PER_KNOT - V_MIN_KNOTS)


def rho_to_airspeed(rho):
    """Trim airspeed U0(rho) in m/s (any shape)."""
    return (V_MIN_KNOTS + np.asarray(rho, dtype=float) / RHO_PER_KNOT) * MPS_PER_KNOT


@dataclass(frozen=True)
class VtolDerivatives:
    """Stability and control derivatives in SI at one rho (MATH §7.2 table), per unit mass/inertia.

    A_si: (4, 4) = S^-1 A(rho) S; B_si: (4, 2) = S^-1 B(rho); U0: trim airspeed (m/s);
    r: (3,) residuals of the theta column against the rigid-body prediction
    (r1 = a14 - (X_w U0 - g), r2 = a24 - Z_w U0, r3 = a34 - M_w U0), SI.
    """

    A_si: np.ndarray
    B_si: np.ndarray
    U0: float
    r: np.ndarray

    @classmethod
    def from_plant(cls, plant, rho: float, g: float) -> "VtolDerivatives":
        r = np.atleast_1d(float(rho))
        A = plant.part("A_a1", r)
        B = plant.part("B_a2", r)
        A_si = A * S_DIAG[None, :] / S_DIAG[:, None]
        B_si = B / S_DIAG[:, None]
        U0 = float(rho_to_airspeed(rho))
        res = np.array([
            A_si[0, 3] - (A_si[0, 1] * U0 - g),
            A_si[1, 3] - A_si[1, 1] * U0,
            A_si[2, 3] - A_si[2, 1] * U0,
        ])
        return cls(A_si=A_si, B_si=B_si, U0=U0, r=res)


class VtolInterface:
    """The LPV interface of ``n_agents`` VTOLs in one MuJoCo model.

    model: compiled scene whose agent i has joints ``{prefix(i)}slide_x``, ``slide_z``, ``pitch``
    (see :func:`sim.scenes.build_scene`); plant: ``lpvctrl.load_plant("vtol")``;
    mode: ``"physics"`` (force split of MATH §7.2 step 4) or ``"emulation"`` (step 6 iii).
    """

    nx, nu, ny, nw = 4, 2, 1, 5

    def __init__(self, model: mujoco.MjModel, plant, n_agents: int, mode: str = "physics",
                 prefixes: list[str] | None = None):
        if mode not in ("physics", "emulation"):
            raise ValueError(f"mode: expected 'physics' or 'emulation', got {mode!r}")
        if plant.n != 4 or plant.nu != 2 or plant.s != 1:
            raise ValueError(f"plant: expected the VTOL plant (n=4, nu=2, s=1), got {plant!r}")
        self.model = model
        self.plant = plant
        self.mode = mode
        self.n_agents = int(n_agents)
        prefixes = prefixes if prefixes is not None else [f"agent{i}/" for i in range(self.n_agents)]
        if len(prefixes) != self.n_agents:
            raise ValueError(f"prefixes: expected {self.n_agents}, got {len(prefixes)}")
        # named accessors -> dof / qpos addresses, once
        self.dof_x = np.array([model.joint(p + "slide_x").dofadr[0] for p in prefixes])
        self.dof_z = np.array([model.joint(p + "slide_z").dofadr[0] for p in prefixes])
        self.dof_th = np.array([model.joint(p + "pitch").dofadr[0] for p in prefixes])
        self.qpos_x = np.array([model.joint(p + "slide_x").qposadr[0] for p in prefixes])
        self.qpos_z = np.array([model.joint(p + "slide_z").qposadr[0] for p in prefixes])
        self.qpos_th = np.array([model.joint(p + "pitch").qposadr[0] for p in prefixes])
        bodies = [model.body(p + "airframe") for p in prefixes]
        self.mass = np.array([b.mass[0] for b in bodies])
        self.iyy = np.array([b.inertia[1] for b in bodies])
        self.g = float(-model.opt.gravity[2])
        lo, hi = float(plant.box.lower[0]), float(plant.box.upper[0])
        self.rho_lo, self.rho_hi = lo, hi
        # derivatives are affine in rho: cache the two coefficient sets
        d0 = VtolDerivatives.from_plant(plant, 0.0, self.g)
        d1 = VtolDerivatives.from_plant(plant, 1.0, self.g)
        self._A0, self._A1 = d0.A_si, d1.A_si - d0.A_si
        self._B0, self._B1 = d0.B_si, d1.B_si - d0.B_si
        self._B1w_si = 1.0 / S_DIAG[:3]  # w1..w3 (LPV units) -> SI accelerations

    # ---------------------------------------------------------------- state
    def velocities(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(xdot, zdot, thetadot, theta), each (N,), SI."""
        return (data.qvel[self.dof_x].copy(), data.qvel[self.dof_z].copy(),
                data.qvel[self.dof_th].copy(), data.qpos[self.qpos_th].copy())

    def state(self, data: mujoco.MjData, U0) -> np.ndarray:
        """LPV state x: (N, 4) in ft/s, ft/s (down), deg/s, deg, against trim airspeed U0 (m/s)."""
        xd, zd, q, th = self.velocities(data)
        x_si = np.stack([xd - U0, -zd, q, th], axis=1)
        return x_si * S_DIAG

    def output(self, data: mujoco.MjData, U0, noise=None) -> np.ndarray:
        """Measurement y = x2 (vertical velocity, ft/s, down positive) + w5: (N, 1)."""
        y = self.state(data, U0)[:, 1:2]
        if noise is not None:
            y = y + np.asarray(noise, dtype=float).reshape(-1, 1)
        return y

    def airspeed(self, data: mujoco.MjData, wind=None) -> np.ndarray:
        """Measured airspeed V (m/s), (N,), relative to the air mass moving with ``wind`` (N, 2)."""
        xd, zd, _, _ = self.velocities(data)
        if wind is not None:
            xd = xd - wind[:, 0]
            zd = zd - wind[:, 1]
        return np.hypot(xd, zd)

    def rho(self, data: mujoco.MjData, wind=None) -> np.ndarray:
        """Scheduling from the physics: rho = 0.0091 (V - 60 kn), clipped to the box, (N,)."""
        return np.clip(airspeed_to_rho(self.airspeed(data, wind)), self.rho_lo, self.rho_hi)

    def set_trim(self, data: mujoco.MjData, U0) -> None:
        """Put every agent in trimmed level flight at airspeed U0 (m/s, scalar or (N,))."""
        data.qvel[self.dof_x] = U0
        data.qvel[self.dof_z] = 0.0
        data.qvel[self.dof_th] = 0.0
        data.qpos[self.qpos_th] = 0.0

    # ---------------------------------------------------------------- forces
    def derivatives(self, rho) -> tuple[np.ndarray, np.ndarray]:
        """SI derivative matrices at rho (N,): A_si (N, 4, 4), B_si (N, 4, 2)."""
        r = np.asarray(rho, dtype=float).reshape(-1, 1, 1)
        return self._A0 + r * self._A1, self._B0 + r * self._B1

    def forces(self, data: mujoco.MjData, rho, U0, u, w=None, wind=None, U0_dot=0.0) -> np.ndarray:
        """Generalised forces (N, 3) on (slide_x, slide_z, pitch) for inputs u (N, 2).

        rho: (N,) or scalar, schedules the derivatives; U0: trim airspeed (m/s) the deviations are
        taken against; w: (N, 5) LPV-unit disturbances (w4 must be 0); wind: (N, 2) air-mass
        velocity (m/s); U0_dot: trim acceleration feedforward (MATH §7.2 caveat i).
        """
        N = self.n_agents
        u = np.asarray(u, dtype=float).reshape(N, 2)
        rho = np.broadcast_to(np.asarray(rho, dtype=float), (N,))
        U0 = np.broadcast_to(np.asarray(U0, dtype=float), (N,))
        A, B = self.derivatives(rho)
        xd, zd, q, th = self.velocities(data)
        if wind is not None:
            wind = np.asarray(wind, dtype=float).reshape(N, 2)
            xa, za = xd - wind[:, 0], zd - wind[:, 1]
        else:
            xa, za = xd, zd
        acc_w = np.zeros((N, 3))
        if w is not None:
            w = np.asarray(w, dtype=float).reshape(N, 5)
            if np.any(w[:, 3] != 0):
                raise ValueError("w: channel w4 acts on theta' = q and cannot be realised by a force; expected 0")
            acc_w = w[:, :3] * self._B1w_si
        m, iyy, g = self.mass, self.iyy, self.g
        bu = np.einsum("nij,nj->ni", B[:, :3], u)  # SI accelerations from the controls
        if self.mode == "emulation":
            x_si = np.stack([xa - U0, -za, q, th], axis=1)
            a = np.einsum("nij,nj->ni", A[:, :3], x_si) + bu + acc_w
            return np.stack([m * (a[:, 0] + U0_dot), m * g - m * a[:, 1], iyy * a[:, 2]], axis=1)
        c, s = np.cos(th), np.sin(th)
        ub = xa * c + za * s - U0          # body-axis airspeed deviation
        wb = xa * s - za * c               # body-normal airspeed, down positive (w + U0 theta)
        r1 = A[:, 0, 3] - (A[:, 0, 1] * U0 - g)
        r2 = A[:, 1, 3] - A[:, 1, 1] * U0
        r3 = A[:, 2, 3] - A[:, 2, 1] * U0
        fx = m * (A[:, 0, 0] * ub + A[:, 0, 1] * wb + A[:, 0, 2] * q + r1 * th + bu[:, 0] + acc_w[:, 0])
        fz = m * (A[:, 1, 0] * ub + A[:, 1, 1] * wb + A[:, 1, 2] * q + r2 * th + bu[:, 1] + acc_w[:, 1])
        my = iyy * (A[:, 2, 0] * ub + A[:, 2, 1] * wb + A[:, 2, 2] * q + r3 * th + bu[:, 2] + acc_w[:, 2])
        thrust = m * g
        FX = fx * c + (fz - thrust) * s + m * U0_dot
        FZ = fx * s - (fz - thrust) * c
        return np.stack([FX, FZ, my], axis=1)

    def apply(self, data: mujoco.MjData, rho, U0, u, w=None, wind=None, U0_dot=0.0) -> np.ndarray:
        """Compute :meth:`forces` and write them into ``data.qfrc_applied``; returns them (N, 3)."""
        f = self.forces(data, rho, U0, u, w=w, wind=wind, U0_dot=U0_dot)
        data.qfrc_applied[self.dof_x] = f[:, 0]
        data.qfrc_applied[self.dof_z] = f[:, 1]
        data.qfrc_applied[self.dof_th] = f[:, 2]
        return f
