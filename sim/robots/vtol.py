"""The VTOL robot (MATH §7.2): a planar helicopter on slide-x/slide-z/pitch hinge in an airspace
with ground and sky; LPV interface, gust scenario, fidelity rig, camera and gust-as-disturbance
map, registered as ``"vtol"`` (model ``models/vtol/``, plant ``vtol``).

MuJoCo state -> LPV state, in the model's units (ft/s, degrees):
    x1 = S (xdot - U0),  x2 = -S zdot (down positive),  x3 = S thetadot,  x4 = S theta,
with S = 3.28084 ft/m for velocities and 57.2958 deg/rad for angles. The scheduling parameter
comes from the physics: rho = 0.0091 (V - 60) with V the measured airspeed in knots, clipped to
the plant's box. Inputs u = (collective, cyclic) stay in LPV units.

Rotors: the rig's actuators ``rotor_collective`` and ``rotor_cyclic`` (models/vtol/robot.xml,
first-order ``filter`` dynamics, T = 0.08 s) lag the commanded u; the forces act on their
activations a (the rotor's collective and cyclic), so the airframe sees a, not u. The physical
plant (``vtol_physical``, n = 6) models the lag (its states 5-6 are a); the paper's plant
(``vtol``, n = 4) does not, and its runs list the rotor under ``not_covered``.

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
import scipy.linalg

import lpvctrl

from ..loop import Agents, SchedulingMonitor, Signals
from ..lpvfit import input_sequence, lpv_zoh_sim, max_entry_rel, rel, zoh_integral, central_jacobian
from ..view import RobotView, add_line
from ..scenes import build_scene
from .base import Robot, register

__all__ = [
    "NAME", "FT_PER_M", "DEG_PER_RAD", "MPS_PER_KNOT", "S_DIAG", "airspeed_to_rho", "rho_to_airspeed",
    "ROTOR_ACTUATORS", "aero_parts", "plant_rotor_lag", "VtolDerivatives", "VtolInterface", "VtolGust",
    "gust_w", "anchors", "linearise", "linearise_transition", "table", "trajectory_errors", "rotor_steps", "Vtol",
    "ROBOT",
]

NAME = "vtol"

#: lateral spacing (m) of VTOL agents; they fly side by side in parallel vertical planes
SPACING_Y = 18.0
#: agents per row before a new row starts behind (x) the first
ROW = 10
SPACING_X = 40.0
#: odd agents fly this far ahead (m), so that graph edges between non-adjacent agents are visible
STAGGER_X = 16.0

FT_PER_M = 3.28084
DEG_PER_RAD = 180.0 / np.pi
MPS_PER_KNOT = 0.514444
#: x_LPV = S x_SI for x_SI = (u m/s, w m/s, q rad/s, theta rad)
S_DIAG = np.array([FT_PER_M, FT_PER_M, DEG_PER_RAD, DEG_PER_RAD])
RHO_PER_KNOT = 0.0091
V_MIN_KNOTS = 60.0


#: the rig's rotor actuators (per agent, behind its prefix): the lag of (collective, cyclic)
ROTOR_ACTUATORS = ("rotor_collective", "rotor_cyclic")


def plant_rotor_lag(plant) -> float | None:
    """The rotor time constant T (s) a VTOL plant models, or None where it models none.

    n = 4 (the paper's ``vtol``): None. n = 6 (``vtol_physical``): the states 5-6 must be the
    lagged inputs, a' = (u - a) / T: rows 5-6 of A(rho) = [0, -I / T] for every rho, B2 = [0; I / T],
    and no disturbance on them (ValueError naming the block otherwise)."""
    if plant.n == 4:
        return None
    if plant.n != 6 or plant.nu != 2:
        raise ValueError(f"plant: expected a VTOL plant (n = 4, or n = 6 with the rotor lag; nu = 2), got {plant!r}")
    A0, A1 = plant.part("A_a1", [0.0]), plant.part("A_a1", [1.0])
    B0, B1 = plant.part("B_a2", [0.0]), plant.part("B_a2", [1.0])
    T = 1.0 / float(B0[4, 0]) if B0[4, 0] > 0 else float("nan")
    lag_rows = np.hstack([np.zeros((2, 4)), -np.eye(2) / T])
    ok = (np.isfinite(T) and np.allclose(A0[4:], lag_rows, rtol=1e-9, atol=1e-12) and np.allclose(A1[4:], lag_rows)
          and np.allclose(B0, B1) and np.allclose(B0[:4], 0.0) and np.allclose(B0[4:], np.eye(2) / T))
    if not ok:
        raise ValueError(f"plant {plant.name!r}: expected states 5-6 to be the rotor lag a' = (u - a) / T "
                         f"(A rows 5-6 = [0, -I/T], B2 = [0; I/T]), got A rows {A0[4:].tolist()}, B2 {B0.tolist()}")
    if not np.allclose(plant.part("B_a1", [0.0])[4:], 0.0):
        raise ValueError(f"plant {plant.name!r}: B_a1 rows 5-6: expected 0 (the disturbances act on the airframe)")
    return T


def aero_parts(plant, rho) -> tuple[np.ndarray, np.ndarray]:
    """The airframe's (A (4, 4), B (4, 2)) at rho, LPV units: from u (n = 4) or from the rotor's
    lagged inputs a, A's columns 5-6 (n = 6, :func:`plant_rotor_lag`)."""
    r = np.atleast_1d(np.asarray(rho, dtype=float))
    A = plant.part("A_a1", r)
    if plant_rotor_lag(plant) is None:
        return A, plant.part("B_a2", r)
    return A[:4, :4], A[:4, 4:]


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
        A, B = aero_parts(plant, float(rho))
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
    and the rotor actuators ``ROTOR_ACTUATORS`` (see :func:`sim.scenes.build_scene`); plant:
    ``lpvctrl.load_plant("vtol")`` or ``"vtol_physical"`` (with the rotor lag: ``rotor_lag``);
    mode: ``"physics"`` (force split of MATH §7.2 step 4) or ``"emulation"`` (step 6 iii).
    The forces act on the rotor's activations (:meth:`rotor`), which lag the commands (:meth:`command`).
    """

    nx, nu, ny, nw = 4, 2, 1, 5

    def __init__(self, model: mujoco.MjModel, plant, n_agents: int, mode: str = "physics",
                 prefixes: list[str] | None = None):
        if mode not in ("physics", "emulation"):
            raise ValueError(f"mode: expected 'physics' or 'emulation', got {mode!r}")
        if plant.n not in (4, 6) or plant.nu != 2 or plant.s != 1:
            raise ValueError(f"plant: expected a VTOL plant (n=4, or n=6 with the rotor lag; nu=2, s=1), got {plant!r}")
        #: the rotor time constant the plant models (None: the plant has no rotor states)
        self.rotor_lag = plant_rotor_lag(plant)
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
        try:
            acts = [[model.actuator(p + a).id for a in ROTOR_ACTUATORS] for p in prefixes]
        except KeyError as exc:
            raise ValueError(f"model: expected the rotor actuators {ROTOR_ACTUATORS} of every agent "
                             f"(models/vtol/robot.xml): {exc}") from None
        self.act_rotor = np.array(acts, dtype=int)                  # (N, 2) actuator ids
        self.act_adr = model.actuator_actadr[self.act_rotor]        # (N, 2) their addresses in data.act
        filt = (int(mujoco.mjtDyn.mjDYN_FILTER), int(mujoco.mjtDyn.mjDYN_FILTEREXACT))
        if (self.act_adr < 0).any() or any(int(model.actuator_dyntype[a]) not in filt for a in self.act_rotor.ravel()):
            raise ValueError("model: expected the rotor actuators to have first-order dynamics (dyntype 'filter')")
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
        """Put every agent in trimmed level flight at airspeed U0 (m/s, scalar or (N,)), its rotor
        at trim (commanded and lagged inputs 0)."""
        data.qvel[self.dof_x] = U0
        data.qvel[self.dof_z] = 0.0
        data.qvel[self.dof_th] = 0.0
        data.qpos[self.qpos_th] = 0.0
        data.act[self.act_adr] = 0.0
        data.ctrl[self.act_rotor] = 0.0

    # ---------------------------------------------------------------- rotor
    def rotor(self, data: mujoco.MjData) -> np.ndarray:
        """The rotor's (collective, cyclic) now, the lagged inputs the forces act on: (N, 2), LPV units."""
        return data.act[self.act_adr].copy()

    def command(self, data: mujoco.MjData, u) -> None:
        """Command (collective, cyclic) u (N, 2): the rotor actuators' ctrl, which their activations follow."""
        data.ctrl[self.act_rotor] = np.asarray(u, dtype=float).reshape(self.n_agents, 2)

    def time_constants(self) -> np.ndarray:
        """The rig's rotor time constants (N, 2), s: each actuator's dynprm[0]."""
        return self.model.actuator_dynprm[self.act_rotor, 0].copy()

    def rotor_mean(self, data: mujoco.MjData, h: float) -> np.ndarray:
        """The rotor's (collective, cyclic) averaged over the next step of h s with the command held:
        c + (a - c) (T / h)(1 - exp(-h / T)), exact for the first-order lag (N, 2). The forces are
        affine in it, so applying them from this mean over the step is the lag's exact effect
        (to the state's own change within the step)."""
        a, c, T = self.rotor(data), data.ctrl[self.act_rotor], self.time_constants()
        return c + (a - c) * (T / h) * -np.expm1(-h / T)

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

        Called at every RK4 stage of every physics step (the runs' and the fidelity report's
        mjcb_control): a scalar rho and U0 evaluate the derivatives once for all agents, and every
        entry is the same arithmetic as :meth:`derivatives` and the loops' einsum, term by term.
        """
        N = self.n_agents
        u = np.asarray(u, dtype=float).reshape(N, 2)
        rho = np.asarray(rho, dtype=float)
        U0 = np.asarray(U0, dtype=float)
        if rho.ndim:  # per agent: (N, 1, 1) against the (4, 4) coefficients, as derivatives() does
            r = np.broadcast_to(rho, (N,)).reshape(N, 1, 1)
            A, B = self._A0[:3] + r * self._A1[:3], self._B0[:3] + r * self._B1[:3]
            col = lambda M, i, j: M[:, i, j]  # noqa: E731
        else:
            A, B = self._A0[:3] + rho * self._A1[:3], self._B0[:3] + rho * self._B1[:3]
            col = lambda M, i, j: M[i, j]  # noqa: E731
        if U0.ndim:
            U0 = np.broadcast_to(U0, (N,))
        qv = data.qvel
        xd, zd, q, th = qv[self.dof_x], qv[self.dof_z], qv[self.dof_th], data.qpos[self.qpos_th]
        if wind is not None:
            wind = np.asarray(wind, dtype=float).reshape(N, 2)
            xa, za = xd - wind[:, 0], zd - wind[:, 1]
        else:
            xa, za = xd, zd
        u0, u1 = u[:, 0], u[:, 1]
        # SI accelerations from the controls, row by row (the einsum's two products, summed in order)
        bu = [col(B, i, 0) * u0 + col(B, i, 1) * u1 for i in range(3)]
        if w is not None:
            w = np.asarray(w, dtype=float).reshape(N, 5)
            if np.any(w[:, 3] != 0):
                raise ValueError("w: channel w4 acts on theta' = q and cannot be realised by a force; expected 0")
            acc = w[:, :3] * self._B1w_si
            aw = [acc[:, 0], acc[:, 1], acc[:, 2]]
        else:
            aw = [0.0, 0.0, 0.0]
        m, iyy, g = self.mass, self.iyy, self.g
        if self.mode == "emulation":
            x_si = (xa - U0, -za, q, th)
            a = [((col(A, i, 0) * x_si[0] + col(A, i, 1) * x_si[1]) + col(A, i, 2) * x_si[2]) + col(A, i, 3) * x_si[3]
                 for i in range(3)]
            a = [a[i] + bu[i] + aw[i] for i in range(3)]
            out = np.empty((N, 3))
            out[:, 0] = m * (a[0] + U0_dot)
            out[:, 1] = m * g - m * a[1]
            out[:, 2] = iyy * a[2]
            return out
        c, s = np.cos(th), np.sin(th)
        ub = xa * c + za * s - U0          # body-axis airspeed deviation
        wb = xa * s - za * c               # body-normal airspeed, down positive (w + U0 theta)
        r1 = col(A, 0, 3) - (col(A, 0, 1) * U0 - g)
        r2 = col(A, 1, 3) - col(A, 1, 1) * U0
        r3 = col(A, 2, 3) - col(A, 2, 1) * U0
        fx = m * (col(A, 0, 0) * ub + col(A, 0, 1) * wb + col(A, 0, 2) * q + r1 * th + bu[0] + aw[0])
        fz = m * (col(A, 1, 0) * ub + col(A, 1, 1) * wb + col(A, 1, 2) * q + r2 * th + bu[1] + aw[1])
        my = iyy * (col(A, 2, 0) * ub + col(A, 2, 1) * wb + col(A, 2, 2) * q + r3 * th + bu[2] + aw[2])
        thrust = m * g
        out = np.empty((N, 3))
        out[:, 0] = fx * c + (fz - thrust) * s + m * U0_dot
        out[:, 1] = fx * s - (fz - thrust) * c
        out[:, 2] = my
        return out

    def apply(self, data: mujoco.MjData, rho, U0, u, w=None, wind=None, U0_dot=0.0) -> np.ndarray:
        """Compute :meth:`forces` and write them into ``data.qfrc_applied``; returns them (N, 3)."""
        f = self.forces(data, rho, U0, u, w=w, wind=wind, U0_dot=U0_dot)
        data.qfrc_applied[self.dof_x] = f[:, 0]
        data.qfrc_applied[self.dof_z] = f[:, 1]
        data.qfrc_applied[self.dof_th] = f[:, 2]
        return f


def anchors(n: int) -> np.ndarray:
    """(n, 3) attachment frames: side by side ``SPACING_Y`` apart, odd agents ``STAGGER_X`` ahead,
    rows of ``ROW`` agents ``SPACING_X`` behind each other."""
    a = np.zeros((n, 3))
    idx = np.arange(n)
    a[:, 1] = (idx % ROW - (min(n, ROW) - 1) / 2) * SPACING_Y
    a[:, 0] = -(idx // ROW) * SPACING_X + STAGGER_X * (idx % 2)
    return a


# ===================================================================== scenario
class VtolGust(Agents):
    """N VTOLs in trimmed level flight at ``rho_trim`` (airspeed U0), agents ``gust_agents``
    hit by an air-mass gust ``gust_wind`` = (W_x, W_z) m/s during [gust_start, gust_end).
    Each rigid body's aerodynamics run on its own measured airspeed rho_i. schedule: ``"own"``
    (the first round: each controller runs on its own rho_i, the delay on the mean) or
    ``"common"`` (the physical controller: every controller and the delay run on the formation's
    commanded trim rho_bar = rho_trim, so only the plants see their own rho_i, MATH §9.3).
    The rotors lag the controllers' u in every run (the rig's ``rotor_*`` actuators); ``lag`` is
    the time constant the plant models (None for the paper's plant, which has no rotor states:
    then the lag is listed under ``not_covered``), and the envelope checks the rig's
    (:meth:`actuator_time_constant`) against it. rotor: ``"lag"`` (the rig's rotor actuators) or
    ``"ideal"`` (their activations set to each command: the forces of u at once, the rig before
    it had rotors; for isolating the rotor's share of a comparison). The LPV state x is the
    plant's: (N, 4), or (N, 6) with the rotor's lagged inputs where the plant models them."""

    nu, ny = 2, 1

    def __init__(self, n_agents: int, plant, rho_trim: float = 0.6825, gust_agents=(0, 1),
                 gust_wind=(0.0, 3.0), gust_start: float = 1.0, gust_end: float = 3.0,
                 mode: str = "physics", schedule: str = "own", rotor: str = "lag"):
        if schedule not in ("own", "common"):
            raise ValueError(f"schedule: expected 'own' or 'common', got {schedule!r}")
        if rotor not in ("lag", "ideal"):
            raise ValueError(f"rotor: expected 'lag' or 'ideal', got {rotor!r}")
        self.rotor = rotor
        self.schedule = schedule
        self.n = int(n_agents)
        self.scene = build_scene(ROBOT, self.n)
        self.model = self.scene.model
        self.iface = VtolInterface(self.model, plant, self.n, mode=mode)
        #: the rotor time constant the plant models (None: none; sim.closedloop's envelope reads it)
        self.lag = self.iface.rotor_lag
        self.rho_trim = float(rho_trim)
        self.U0 = float(rho_to_airspeed(rho_trim))
        self.gust_mask = np.zeros(self.n, dtype=bool)
        self.gust_mask[[g for g in gust_agents if g < self.n]] = True
        self.gust = np.asarray(gust_wind, dtype=float)
        self.gust_window = (gust_start, gust_end)
        self.u = np.zeros((self.n, 2))
        box = plant.box
        self._monitor_args = (float(box.lower[0]), float(box.upper[0]), float(box.rate[0]))
        self.monitor = None  # the loop's envelope monitor watches every run (sim.envelope)
        self._airframe = np.array([self.model.body(f"agent{i}/airframe").id for i in range(self.n)])

    def events(self) -> dict:
        return {"gust_agents": np.flatnonzero(self.gust_mask).tolist(), "gust_window": list(self.gust_window),
                "gust_wind_mps": self.gust.tolist(), "rho_trim": self.rho_trim, "U0_mps": self.U0,
                "schedule": self.schedule, "rotor": self.rotor, "rotor_time_constant_s": self.actuator_time_constant()}

    def wind(self, t):
        w = np.zeros((self.n, 2))
        if self.gust_window[0] <= t < self.gust_window[1]:
            w[self.gust_mask] = self.gust
        return w

    def reset(self, data, rng):
        self.iface.set_trim(data, self.U0)
        self.u = np.zeros((self.n, 2))
        mujoco.mj_forward(self.model, data)

    def measure(self, data, t):
        x = self.iface.state(data, self.U0)
        y = x[:, 1:2].copy()
        if self.lag is not None:  # the plant's rotor states: the lagged inputs
            x = np.hstack([x, self.iface.rotor(data)])
        return x, y

    def scheduling(self, data, t):
        rho = self.iface.rho(data, self.wind(t))[:, None]
        return rho, np.array([float(rho.mean())])

    def signals(self, data, t) -> Signals:
        # each plant's own rho_i, unclipped, so that leaving the box is seen
        plant = airspeed_to_rho(self.iface.airspeed(data, self.wind(t)))[:, None]
        if self.schedule == "common":
            c = np.full((self.n, 1), self.rho_trim)
            return Signals(plant, c, np.array([self.rho_trim]), np.array([self.rho_trim]))
        rho, rho_delay = self.scheduling(data, t)
        return Signals(plant, rho, np.array([self.rho_trim]), rho_delay)

    def actuator_time_constant(self) -> float:
        """The rig's slowest rotor time constant (s; 0 for the ideal rotor): what the plant's lag must cover."""
        return 0.0 if self.rotor == "ideal" else float(np.max(self.iface.time_constants()))

    @property
    def actuator_coverage(self) -> str:
        """What the plant says of the actuators where it models none (the video's certificate line)."""
        if self.rotor == "ideal":
            return "none: the rig's rotor is ideal (the forces of (collective, cyclic) at once), as the plant"
        return (f"none: the plant has no rotor states (the rig's rotors lag collective and cyclic, "
                f"first order, {self.actuator_time_constant():g} s)")

    def uncovered(self) -> dict:
        if self.lag is not None:  # the plant models the rotor lag; the envelope checks the rig's against it
            return {}
        if self.rotor == "ideal":
            return {"actuators": {"what": "ideal rotor: the forces of (collective, cyclic) are applied at once "
                                          "(no rotor lag in rig or plant; a real rotor lags)", "lag_s": 0.0}}
        return {"actuators": {"what": "the rig's rotors lag (collective, cyclic) by a first-order lag; this plant "
                                      "has no rotor states (vtol_physical has them)",
                              "lag_s": self.actuator_time_constant()}}

    def actuate(self, data, t, u):
        self.u = np.asarray(u, dtype=float).copy()
        self.iface.command(data, self.u)
        if self.rotor == "ideal":  # the activation at the command: it stays there (act' = 0)
            data.act[self.iface.act_adr] = self.u

    def after_control(self, data, t, control_dt):
        pass

    def physics_substep(self, data, t):
        wind = self.wind(t)
        a = self.iface.rotor_mean(data, self.model.opt.timestep)  # what the rotor applies over this step
        self.iface.apply(data, self.iface.rho(data, wind), self.U0, a, wind=wind)

    def positions(self, data):
        return data.xpos[self._airframe].copy()


# ===================================================================== network twin
def gust_w(traj, plant):
    """w(t) (N, 5) of a vertical air-mass gust W_z (m/s): it shifts the body-normal airspeed, so
    it enters as w_1..3 = A(rho)[0:3, 1] * W_z * 3.28084 (ft/s), with rho frozen at trim."""
    ev = traj.events
    t0, t1 = ev["gust_window"]
    mask = np.zeros(traj.n_agents, dtype=bool)
    mask[ev["gust_agents"]] = True
    wz = float(ev["gust_wind_mps"][1]) * FT_PER_M
    col = plant.part("A_a1", [ev["rho_trim"]])[:3, 1]
    if float(ev["gust_wind_mps"][0]) != 0.0:
        raise ValueError("gust: only vertical gusts are mapped to w in this comparison")

    def w(t):
        out = np.zeros((traj.n_agents, plant.nw))
        if t0 <= t < t1:
            out[mask, :3] = col * wz
        return out

    return w


# ===================================================================== fidelity
T_MAP = np.diag([1.0, -1.0, 1.0, 1.0])  # (xdot, zdot, thetadot, theta) -> (u, w, q, theta)


# ===================================================================== VTOL
class _VtolRig:
    """One VTOL in its own scene, with helpers to set the reduced state
    z = (xdot, zdot, thdot, th, a_collective, a_cyclic): SI, and the rotor's lagged inputs (its
    actuators' activations, LPV units)."""

    def __init__(self, plant, mode: str = "physics"):
        self.scene = build_scene(ROBOT, 1)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.iface = VtolInterface(self.model, plant, 1, mode=mode)
        self.plant = plant

    def set_z(self, z: np.ndarray) -> None:
        i = self.iface
        d = self.data
        d.qvel[i.dof_x] = z[0]
        d.qvel[i.dof_z] = z[1]
        d.qvel[i.dof_th] = z[2]
        d.qpos[i.qpos_th] = z[3]
        d.act[i.act_adr[0]] = z[4:6]

    def get_z(self) -> np.ndarray:
        xd, zd, q, th = self.iface.velocities(self.data)
        return np.concatenate([[xd[0], zd[0], q[0], th[0]], self.iface.rotor(self.data)[0]])

    def command(self, u: np.ndarray) -> None:
        self.data.ctrl[self.iface.act_rotor[0]] = u

    def zdot(self, z: np.ndarray, u: np.ndarray, rho: float) -> np.ndarray:
        """Continuous dynamics from MuJoCo at z, command u, frozen rho: (xddot, zddot, thddot,
        thdot, a') with the forces from the rotor's activations a = z[4:6] and a' MuJoCo's act_dot."""
        self.set_z(z)
        self.command(u)
        mujoco.mj_kinematics(self.model, self.data)
        U0 = float(rho_to_airspeed(rho))
        self.iface.apply(self.data, rho, U0, z[None, 4:6])
        mujoco.mj_forward(self.model, self.data)
        i = self.iface
        return np.concatenate([[self.data.qacc[i.dof_x][0], self.data.qacc[i.dof_z][0],
                                self.data.qacc[i.dof_th][0], z[2]], self.data.act_dot[i.act_adr[0]]])


def _to_lpv(Az: np.ndarray, Bz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SI linearisation in z = (xdot, zdot, thdot, th[, a]) -> LPV units (ft/s, deg; a is in LPV units)."""
    Tm = np.eye(Az.shape[0])
    Tm[:4, :4] = np.diag(S_DIAG) @ T_MAP
    return Tm @ Az @ np.linalg.inv(Tm), Tm @ Bz


def _z0(rho: float) -> np.ndarray:
    return np.array([float(rho_to_airspeed(rho)), 0.0, 0.0, 0.0, 0.0, 0.0])


def linearise(plant, rho: float, eps: float = 1e-6, mode: str = "physics",
              rig: _VtolRig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B) in LPV units by central differences of MuJoCo's qacc and act_dot at
    trim(rho), in the plant's state: for the paper's plant (n = 4, no rotor states) the airframe's
    (4, 4), (4, 2) from the rotor's lagged inputs a; for the lagged plant (n = 6) the airframe
    and rotor's (6, 6), (6, 2) from the commanded u."""
    rig = rig or _VtolRig(plant, mode)
    z0, u0 = _z0(rho), np.zeros(2)
    Az = central_jacobian(lambda z: rig.zdot(z, u0, rho), z0, eps)
    Bz = central_jacobian(lambda u: rig.zdot(z0, u, rho), u0, eps)
    A, B = _to_lpv(Az, Bz)
    if plant.n == 4:
        return A[:4, :4], A[:4, 4:]
    return A, B


class _ForceCallback:
    """mjcb_control that recomputes the VTOL forces from the rotor's activations at every RK4
    stage (installed in a with-block)."""

    def __init__(self, iface: VtolInterface, rho: float, U0: float):
        self.iface, self.rho, self.U0 = iface, rho, U0

    def __call__(self, model, data):
        self.iface.apply(data, self.rho, self.U0, self.iface.rotor(data))

    def __enter__(self):
        mujoco.set_mjcb_control(self)
        return self

    def __exit__(self, *exc):
        mujoco.set_mjcb_control(None)
        return False


def linearise_transition(plant, rho: float, eps: float = 1e-6,
                         rig: _VtolRig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Discrete linearisation of one RK4 mj_step (forces in mjcb_control), to continuous time, in
    the plant's state (as :func:`linearise`; for n = 4 the rotor's activation is set to the
    command, so it stays put over the step: the airframe under a held a)."""
    rig = rig or _VtolRig(plant)
    h = rig.model.opt.timestep
    z0 = _z0(rho)
    n = 6 if plant.n == 6 else 4
    cb = _ForceCallback(rig.iface, rho, float(rho_to_airspeed(rho)))

    def step(z, u):
        mujoco.mj_resetData(rig.model, rig.data)
        rig.set_z(z)
        rig.command(u)
        mujoco.mj_step(rig.model, rig.data)
        return rig.get_z()[:n]

    Ad = np.zeros((n, n))
    Bd = np.zeros((n, 2))
    zero = np.zeros(2)
    with cb:
        for k in range(n):
            dz = np.zeros(6)
            dz[k] = eps
            Ad[:, k] = (step(z0 + dz, zero) - step(z0 - dz, zero)) / (2 * eps)
        for k in range(2):
            du = np.zeros(2)
            du[k] = eps
            if n == 6:
                Bd[:, k] = (step(z0, du) - step(z0, -du)) / (2 * eps)
            else:  # the rotor held at the command: a = u over the step
                da = np.concatenate([np.zeros(4), du])
                Bd[:, k] = (step(z0 + da, du) - step(z0 - da, -du)) / (2 * eps)
    Az = np.real(scipy.linalg.logm(Ad)) / h
    Bz = np.linalg.solve(zoh_integral(Az, h), Bd)
    return _to_lpv(Az, Bz)


def table(plant, rhos, mode: str = "physics") -> list[dict]:
    rig = _VtolRig(plant, mode)
    rows = []
    for rho in rhos:
        A_ref = plant.part("A_a1", [rho])
        B_ref = plant.part("B_a2", [rho])
        A_c, B_c = linearise(plant, rho, rig=rig)
        A_t, B_t = linearise_transition(plant, rho, rig=rig)
        rows.append({
            "rho": float(rho), "V_knots": float(60 + rho / 0.0091),
            "central": {"A_rel": rel(A_c, A_ref), "B_rel": rel(B_c, B_ref),
                        "A_max_entry_rel": max_entry_rel(A_c, A_ref),
                        "B_max_entry_rel": max_entry_rel(B_c, B_ref)},
            "transition": {"A_rel": rel(A_t, A_ref), "B_rel": rel(B_t, B_ref),
                           "A_max_entry_rel": max_entry_rel(A_t, A_ref),
                           "B_max_entry_rel": max_entry_rel(B_t, B_ref)},
        })
    return rows


def trajectory_errors(plant, amplitudes, rho: float = 0.6825, seconds: float = 3.0) -> list[dict]:
    """Same input u(t) = amp * shape(t) (LPV units) through MuJoCo (forces per RK4 stage) and the
    LPV model at frozen rho; relative error max|x_mj - x_lpv| / max|x_lpv| per amplitude. The
    plant's state: with the rotor lag (n = 6) u is the rotor's command and the lagged inputs are
    compared too; without (n = 4) the rotor's activation is set to u at every step (the airframe
    under the input itself, as the paper's plant takes it). Every amplitude is one VTOL of one
    scene (independent bodies, stepped together: the callback's per-stage Python once for all)."""
    amps = np.asarray(amplitudes, dtype=float).reshape(-1)
    n = amps.size
    scene = build_scene(ROBOT, n)
    model = scene.model
    data = mujoco.MjData(model)
    iface = VtolInterface(model, plant, n)
    h = model.opt.timestep
    steps = int(round(seconds / h))
    t = np.arange(steps) * h
    shape = input_sequence(t, 2)
    A = plant.part("A_a1", [rho])
    B = plant.part("B_a2", [rho])
    U0 = float(rho_to_airspeed(rho))
    lagged = plant.n == 6

    def state():
        x = iface.state(data, U0)
        return np.concatenate([x, iface.rotor(data)], axis=1) if lagged else x

    mujoco.mj_resetData(model, data)
    iface.set_trim(data, U0)
    x_mj = np.zeros((steps + 1, n, plant.n))
    x_mj[0] = state()
    with _ForceCallback(iface, rho, U0):
        for k in range(steps):
            uk = amps[:, None] * shape[k][None, :]
            iface.command(data, uk)
            if not lagged:
                data.act[iface.act_adr] = uk
            mujoco.mj_step(model, data)
            x_mj[k + 1] = state()
    out = []
    for j, amp in enumerate(amps):
        x_lpv = lpv_zoh_sim(A, B, amp * shape, h)
        err = float(np.max(np.abs(x_mj[:, j] - x_lpv)) / max(np.max(np.abs(x_lpv)), 1e-300))
        out.append({"amplitude": float(amp), "rel_error": err,
                    "max_abs_state": np.max(np.abs(x_lpv), axis=0).tolist(),
                    "max_pitch_deg": float(np.max(np.abs(x_mj[:, j, 3])))})
    return out


def rotor_steps(plant, size: float = 1.0, rho: float = 0.6825) -> dict:
    """The rig's rotor actuators against the lag the plant models: a step of ``size`` (LPV units)
    on each command from trim, the activation's measured 63 % time (linear interpolation on the
    physics steps, forces applied as in the runs), beside each actuator's dynprm[0] and the
    plant's T (None where it models no rotor)."""
    rig = _VtolRig(plant)
    h = rig.model.opt.timestep
    U0 = float(rho_to_airspeed(rho))
    T_rig = rig.iface.time_constants()[0]
    out = {}
    cb = _ForceCallback(rig.iface, rho, U0)
    for ch, name in enumerate(ROTOR_ACTUATORS):
        mujoco.mj_resetData(rig.model, rig.data)
        rig.iface.set_trim(rig.data, U0)
        u = np.zeros(2)
        u[ch] = size
        rig.command(u)
        steps = int(np.ceil(3 * T_rig[ch] / h))
        a = np.zeros(steps + 1)
        with cb:
            for k in range(steps):
                mujoco.mj_step(rig.model, rig.data)
                a[k + 1] = rig.iface.rotor(rig.data)[0, ch] / size
        k = int(np.argmax(a >= 1 - np.exp(-1.0)))
        t63 = h * (k - 1 + (1 - np.exp(-1.0) - a[k - 1]) / (a[k] - a[k - 1]))
        out[name] = {"t63_s": float(t63), "dynprm_s": float(T_rig[ch])}
    return {"actuators": out, "plant": plant.name, "plant_lag_s": plant_rotor_lag(plant), "timestep_s": h,
            "step": size}


def fidelity_report(plant, quick: bool = False) -> dict:
    """Linearisation table over rho (central differences and one RK4 step) and trajectory errors
    for the plant given (the paper's ``vtol``: the airframe behind the rotor) and, under
    ``rotor``, the same for the lagged physical plant (``vtol_physical``: rig and plant with the
    rotor lag), with the rotor's step responses against the plant's time constant."""
    amps = np.logspace(-3, 1, 5 if quick else 9)
    rhos = np.linspace(0.0, 1.0, 3 if quick else 11)
    seconds = 1.0 if quick else 3.0
    tab = table(plant, rhos)
    traj = trajectory_errors(plant, amps, seconds=seconds)
    phys = plant if plant.n == 6 else lpvctrl.load_plant(Vtol.physical_plant)
    lag_tab = tab if phys is plant else table(phys, rhos)
    rotor = {"plant": phys.name, "linearisation": lag_tab,
             "trajectory": traj if phys is plant else trajectory_errors(phys, amps, seconds=seconds),
             "steps": rotor_steps(phys)}

    def worst_of(rows, meth):
        return max(max(r[meth]["A_rel"], r[meth]["B_rel"]) for r in rows)

    worst, worst_t = worst_of(tab, "central"), worst_of(tab, "transition")
    worst_l = max(worst_of(lag_tab, "central"), worst_of(lag_tab, "transition"))
    T_rig = max(a["dynprm_s"] for a in rotor["steps"]["actuators"].values())
    T_plant = rotor["steps"]["plant_lag_s"]
    summary = {"worst_rel_error_central": worst, "worst_rel_error_transition": worst_t,
               "worst_rel_error_lagged": worst_l, "rotor_time_constant_s": T_rig, "plant_rotor_lag_s": T_plant,
               "target": 1e-3,
               "meets_target": bool(max(worst, worst_t, worst_l) < 1e-3 and T_rig <= T_plant)}
    return {"linearisation": tab, "trajectory": traj, "summary": summary, "rotor": rotor}


# ===================================================================== registration
class Vtol(Robot):
    """Planar VTOL helicopters flying side by side (``anchors``)."""

    name = NAME
    plant = "vtol"
    #: the plant the physical controller is designed and certified for (cruise box, sampled
    #: exchange; its [design] table holds the design options)
    physical_plant = "vtol_physical"
    #: the rotor lag (0.08 s) is in the physical plant (states 5-6) and in the rig (rotor_* actuators);
    #: the envelope checks the rig's time constant against the plant's
    actuators_modelled = True
    #: the demo's stress scenario: a gust whose airspeed mismatch exceeds the certified delta_bar
    stress = {"gust_wind": (0.0, 8.0)}
    robot_file = "vtol/robot.xml"
    env_file = "vtol/airspace.xml"
    defaults = {"agents": 4, "seconds": 15.0, "render_seconds": 16.0, "compare_seconds": 16.0,
                "demo_cases": [(4, 20.0)], "video": "vtol_gust",
                "video_gain": 5.0}  # the demo's video exaggerates deviations (it says so on screen)
    render_lift = 0.0
    render_edge_width = 0.35

    def anchors(self, n):
        return anchors(n)

    def interface(self, model, n_agents, plant=None, **kw):
        return VtolInterface(model, plant if plant is not None else lpvctrl.load_plant(self.plant), n_agents, **kw)

    def scenario(self, n_agents, plant, **kw):
        if plant is not None and self.plant_role(plant) == "physical":  # by content, not by name
            kw.setdefault("schedule", "common")
        return VtolGust(n_agents, plant, **kw)

    def disturbance_start(self, events):
        return float(events["gust_window"][0])

    def network_inputs(self, traj, model, plant):
        return lpvctrl.signals.constant_schedule([traj.events["rho_trim"]], plant.params), gust_w(traj, plant)

    def fidelity_report(self, plant, quick=False):
        return fidelity_report(plant, quick)

    def fidelity_plot(self, rep, ax_lin, ax_traj):
        tab = rep["linearisation"]
        r = [x["rho"] for x in tab]
        for meth, mk in (("central", "o-"), ("transition", "s--")):
            ax_lin.semilogy(r, [x[meth]["A_rel"] for x in tab], mk, label=f"A ({meth})")
            ax_lin.semilogy(r, [x[meth]["B_rel"] for x in tab], mk, label=f"B ({meth})", alpha=0.7)
        lag = rep.get("rotor", {}).get("linearisation")
        if lag is not None and lag is not tab:
            ax_lin.semilogy(r, [max(x["central"]["A_rel"], x["central"]["B_rel"]) for x in lag], "^:",
                            label=f"A, B with the rotor lag ({rep['rotor']['plant']})")
        ax_lin.axhline(1e-3, color="k", lw=0.8, ls=":", label="target 1e-3")
        ax_lin.set_xlabel("rho")
        tr = rep["trajectory"]
        ax_traj.loglog([x["amplitude"] for x in tr], [x["rel_error"] for x in tr], "o-",
                       label="MuJoCo vs LPV (frozen rho)")
        ax_traj.set_xlabel("input amplitude (LPV units)")

    def camera(self, traj):
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        spread = float(np.ptp(traj.positions[0, :, 1])) if traj.n_agents > 1 else 20.0
        cam.distance = max(45.0, 0.9 * spread + 25.0)
        cam.azimuth = 150.0
        cam.elevation = -12.0
        cam.lookat[:] = traj.positions[0].mean(axis=0)
        return cam

    def follow(self, cam, positions):
        cam.lookat[:] = positions.mean(axis=0)

    def render_view(self, model, traj, gain=1.0):
        return VtolView(self, model, traj, gain)


# ===================================================================== rendering
#: trails behind each aircraft: its deviation history, drawn receding at this speed (m/s) in the
#: frame moving with the trim flight, so that a trail is a strip chart of the deviation
TRAIL_RECEDE_MPS = 6.0
GUST_RGBA = (0.1, 0.85, 0.95, 0.9)
DISC_RGBA = (0.25, 0.25, 0.3, 0.45)
THRUST_RGBA = (1.0, 0.55, 0.1, 0.9)
SLOT_RGBA = (1.0, 1.0, 1.0, 0.35)
ROTOR_HEIGHT = 2.05   # rotor centre above the airframe origin (models/vtol/robot.xml)
DISC_RADIUS = 6.5


def _pitch_matrix(theta):
    """Rotation about the pitch hinge axis (0, -1, 0) by theta (nose up for theta > 0)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, -s], [0.0, 1.0, 0.0], [s, 0.0, c]])


class VtolView(RobotView):
    """The VTOL video's view (a :class:`sim.view.RobotView`): everything is drawn in a frame
    moving with the trim flight, so the picture shows the deviations from the trim slots.

    * camera: looks at the formation's trim slots, moving with them at U0;
    * displayed pose: slot + K (physics - slot) for the position, K theta for the pitch, with K the
      visual gain (the video says so on screen when K != 1); white spheres mark the trim slots;
    * rotor disc: tilted with the displayed pitch plus K times the rotor's cyclic (degrees) about
      the pitch axis; the orange arrow along the disc normal is the thrust, its length
      5 m (1 + K dT/T) with dT the normal-force change of the rotor's inputs (collective); the
      rotor's inputs are its lagged states where the plant models them, else the commands;
    * gust: a cyan arrow, wind direction and 3 m per m/s long, below each gusted aircraft while
      the gust acts, and an overlay line;
    * trails: each aircraft's deviation history, receding at ``TRAIL_RECEDE_MPS``.
    """

    supports_gain = True

    def setup(self):
        model, traj = self.model, self.traj
        N = traj.n_agents
        pre = [f"agent{i}/" for i in range(N)]
        self.qx = np.array([model.joint(p + "slide_x").qposadr[0] for p in pre])
        self.qz = np.array([model.joint(p + "slide_z").qposadr[0] for p in pre])
        self.qth = np.array([model.joint(p + "pitch").qposadr[0] for p in pre])
        self.body = np.array([model.body(p + "airframe").id for p in pre])
        for p in pre:  # the drawn disc replaces the model's (which only follows the body pitch)
            model.geom_rgba[model.geom(p + "rotor_disc").id, 3] = 0.0
        self.U0 = float(traj.events.get("U0_mps", 0.0))
        self.p0 = traj.positions[0].copy()
        self.centre0 = self.p0.mean(axis=0)
        plant = self.robot.plants()["paper"]
        d = VtolDerivatives.from_plant(plant, float(traj.events.get("rho_trim", 0.6825)), 9.80665)
        self.B_si = d.B_si
        self.g = 9.80665
        self.cyc_sign = float(np.sign(d.B_si[2, 1]) or 1.0)

    # camera and frame moving with the trim flight
    def _slot(self, k):
        k = np.atleast_1d(k)
        off = np.zeros((k.size, 1, 3))
        off[:, 0, 0] = self.U0 * self.traj.t[k]
        return self.p0[None] + off

    def camera(self):
        cam = self.robot.camera(self.traj)
        cam.lookat[:] = self.centre0
        return cam

    def update_camera(self, cam, k):
        cam.lookat[:] = self.centre0 + np.array([self.U0 * self.traj.t[k], 0.0, 0.0])

    def qpos(self, k):
        q = self.traj.qpos[k].copy()
        trim_x = self.U0 * self.traj.t[k]
        K = self.gain
        q[self.qx] = trim_x + K * (q[self.qx] - trim_x)
        q[self.qz] = K * q[self.qz]
        q[self.qth] = K * q[self.qth]
        return q

    def positions(self, idx, k):
        idx = np.asarray(idx)
        dev = self.traj.positions[idx] - self._slot(idx)
        back = np.zeros((idx.size, 1, 3))
        back[:, 0, 0] = -TRAIL_RECEDE_MPS * (self.traj.t[k] - self.traj.t[idx])
        return self._slot(k) + self.gain * dev + back

    def decorate(self, scene, data, k):
        traj, K = self.traj, self.gain
        slot = self._slot(k)[0]
        lines = []
        for i in range(traj.n_agents):
            b = self.body[i]
            pos, R = data.xpos[b].copy(), data.xmat[b].reshape(3, 3)
            if scene.ngeom < scene.maxgeom:  # trim slot marker
                g = scene.geoms[scene.ngeom]
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.6, 0.6, 0.6]), slot[i],
                                    np.eye(3).ravel(), np.asarray(SLOT_RGBA, np.float32))
                scene.ngeom += 1
            # the rotor's own (collective, cyclic) where the plant models the lag, else the command
            u = traj.x[k, i, 4:6] if traj.x.shape[-1] == 6 else traj.u[k, i]
            theta = float(data.qpos[self.qth[i]])
            tilt = np.deg2rad(K * self.cyc_sign * float(u[1]))
            Rd = _pitch_matrix(theta + tilt)
            centre = pos + R @ np.array([0.0, 0.0, ROTOR_HEIGHT])
            if scene.ngeom < scene.maxgeom:
                g = scene.geoms[scene.ngeom]
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([DISC_RADIUS, 0.04, 0.0]),
                                    centre, Rd.ravel(), np.asarray(DISC_RGBA, np.float32))
                scene.ngeom += 1
            dT = -float(self.B_si[1] @ u) / self.g
            length = max(0.5, 5.0 * (1.0 + K * dT))
            add_line(scene, centre, centre + Rd[:, 2] * length, THRUST_RGBA, 0.25,
                     kind=mujoco.mjtGeom.mjGEOM_ARROW)
        ev = traj.events
        t = float(traj.t[k])
        t0, t1 = ev.get("gust_window", (np.inf, np.inf))
        if t0 <= t < t1:
            wind = np.array([ev["gust_wind_mps"][0], 0.0, ev["gust_wind_mps"][1]], dtype=float)
            speed = float(np.linalg.norm(wind))
            if speed > 0:
                d = wind / speed
                for i in ev["gust_agents"]:
                    if i >= traj.n_agents:
                        continue
                    end = data.xpos[self.body[i]] - d * 3.0
                    add_line(scene, end - d * 3.0 * speed, end, GUST_RGBA, 0.5, kind=mujoco.mjtGeom.mjGEOM_ARROW)
                agents = ", ".join(str(i) for i in ev["gust_agents"] if i < traj.n_agents)
                lines.append(f"GUST on agent {agents}: wind ({wind[0]:+.1f}, {wind[2]:+.1f}) m/s")
        return lines

    def notes(self):
        out = [f"camera: frame moving with trim flight (U0 = {self.U0:.1f} m/s)"]
        if self.gain != 1.0:
            out.append(f"VISUAL GAIN x{self.gain:g}: shown deviations = {self.gain:g} x physics")
        return out


#: the registered VTOL (what its scenarios and rigs build their scenes of)
ROBOT = register(Vtol())
