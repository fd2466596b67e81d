"""Fidelity of the LPV models against the MuJoCo rigid bodies (MATH §7.1, §7.2).

``python -m sim.fidelity {unicycle|vtol} --out FILE.json [--plot renders/fidelity_ROBOT.png]``

(a) Linearisation. The MuJoCo model is linearised at the operating point on a grid of rho and
    converted to continuous time, then compared with the LPV A(rho), B(rho) as relative errors.
    - VTOL: two ways. ``central``: central differences of MuJoCo's continuous dynamics
      (mj_forward -> qacc, with qfrc_applied recomputed from the perturbed state, and
      theta' = qvel); ``transition``: central differences of one RK4 ``mj_step`` with the forces
      recomputed in ``mjcb_control`` at every RK4 stage, then A = logm(A_d)/h and B from the
      zero-order-hold integral. Both in SI, mapped to LPV units with S.
    - Unicycle: central differences of the hand-point map x = R(phi)^T p_h under MuJoCo's
      kinematics (site positions from mj_kinematics, time derivative by central differences
      along qvel = servo setpoint). The hand-point model is exact: also checked away from the
      operating point (residual of x' - A(omega) x - B u at random states and inputs).
(b) Trajectories. One input sequence of growing amplitude through MuJoCo and through the LPV
    model; the relative error against amplitude shows where the linear model stops being
    faithful.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import mujoco
import numpy as np
import scipy.linalg

import lpvctrl

from .scenes import build_scene
from .unicycle import UnicycleInterface
from .vtol import S_DIAG, VtolInterface, rho_to_airspeed

__all__ = [
    "vtol_linearise", "vtol_linearise_transition", "unicycle_linearise", "unicycle_exactness",
    "vtol_trajectory_errors", "unicycle_trajectory_errors", "report", "main",
]

T_MAP = np.diag([1.0, -1.0, 1.0, 1.0])  # (xdot, zdot, thetadot, theta) -> (u, w, q, theta)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """Relative error ||a - b||_F / ||b||_F."""
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def _max_entry_rel(a: np.ndarray, b: np.ndarray) -> float:
    """max_ij |a_ij - b_ij| / max(|b_ij|, 1e-3 max|b|): entry-wise, small entries floored."""
    floor = 1e-3 * float(np.max(np.abs(b)))
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), floor)))


# ===================================================================== VTOL
class _VtolRig:
    """One VTOL in its own scene, with helpers to set the reduced state z = (xdot, zdot, thdot, th)."""

    def __init__(self, plant, mode: str = "physics"):
        self.scene = build_scene("vtol", 1)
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

    def get_z(self) -> np.ndarray:
        xd, zd, q, th = self.iface.velocities(self.data)
        return np.array([xd[0], zd[0], q[0], th[0]])

    def zdot(self, z: np.ndarray, u: np.ndarray, rho: float) -> np.ndarray:
        """Continuous dynamics from MuJoCo: (xddot, zddot, thddot, thdot) at z, u, frozen rho."""
        self.set_z(z)
        mujoco.mj_kinematics(self.model, self.data)
        U0 = float(rho_to_airspeed(rho))
        self.iface.apply(self.data, rho, U0, u[None, :])
        mujoco.mj_forward(self.model, self.data)
        i = self.iface
        return np.array([self.data.qacc[i.dof_x][0], self.data.qacc[i.dof_z][0],
                         self.data.qacc[i.dof_th][0], z[2]])


def _to_lpv(Az: np.ndarray, Bz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SI linearisation in z = (xdot, zdot, thdot, th) -> LPV units (ft/s, deg)."""
    Tm = np.diag(S_DIAG) @ T_MAP
    return Tm @ Az @ np.linalg.inv(Tm), Tm @ Bz


def central_jacobian(f, x0: np.ndarray, eps: float) -> np.ndarray:
    """d f / d x at x0 by central differences: f (n,) -> (m,), returns (m, n)."""
    cols = []
    for k in range(x0.size):
        d = np.zeros_like(x0, dtype=float)
        d[k] = eps
        cols.append((f(x0 + d) - f(x0 - d)) / (2 * eps))
    return np.stack(cols, axis=1)


def vtol_linearise(plant, rho: float, eps: float = 1e-6, mode: str = "physics",
                   rig: _VtolRig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time (A, B) in LPV units by central differences of MuJoCo's qacc, at trim(rho)."""
    rig = rig or _VtolRig(plant, mode)
    z0 = np.array([float(rho_to_airspeed(rho)), 0.0, 0.0, 0.0])
    u0 = np.zeros(2)
    Az = central_jacobian(lambda z: rig.zdot(z, u0, rho), z0, eps)
    Bz = central_jacobian(lambda u: rig.zdot(z0, u, rho), u0, eps)
    return _to_lpv(Az, Bz)


class _ForceCallback:
    """mjcb_control that recomputes the VTOL forces at every RK4 stage (installed in a with-block)."""

    def __init__(self, iface: VtolInterface, rho: float, U0: float):
        self.iface, self.rho, self.U0 = iface, rho, U0
        self.u = np.zeros((1, 2))

    def __call__(self, model, data):
        self.iface.apply(data, self.rho, self.U0, self.u)

    def __enter__(self):
        mujoco.set_mjcb_control(self)
        return self

    def __exit__(self, *exc):
        mujoco.set_mjcb_control(None)
        return False


def _zoh_integral(A: np.ndarray, h: float) -> np.ndarray:
    """int_0^h expm(A s) ds, via the augmented matrix exponential."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A * h
    M[:n, n:] = np.eye(n) * h
    return scipy.linalg.expm(M)[:n, n:]


def vtol_linearise_transition(plant, rho: float, eps: float = 1e-6,
                              rig: _VtolRig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Discrete linearisation of one RK4 mj_step (forces in mjcb_control), to continuous time."""
    rig = rig or _VtolRig(plant)
    h = rig.model.opt.timestep
    U0 = float(rho_to_airspeed(rho))
    z0 = np.array([U0, 0.0, 0.0, 0.0])
    cb = _ForceCallback(rig.iface, rho, U0)

    def step(z, u):
        mujoco.mj_resetData(rig.model, rig.data)
        rig.set_z(z)
        cb.u = u[None, :]
        mujoco.mj_step(rig.model, rig.data)
        return rig.get_z()

    Ad = np.zeros((4, 4))
    Bd = np.zeros((4, 2))
    with cb:
        for k in range(4):
            dz = np.zeros(4)
            dz[k] = eps
            Ad[:, k] = (step(z0 + dz, np.zeros(2)) - step(z0 - dz, np.zeros(2))) / (2 * eps)
        for k in range(2):
            du = np.zeros(2)
            du[k] = eps
            Bd[:, k] = (step(z0, du) - step(z0, -du)) / (2 * eps)
    Az = np.real(scipy.linalg.logm(Ad)) / h
    Bz = np.linalg.solve(_zoh_integral(Az, h), Bd)
    return _to_lpv(Az, Bz)


def vtol_table(plant, rhos, mode: str = "physics") -> list[dict]:
    rig = _VtolRig(plant, mode)
    rows = []
    for rho in rhos:
        A_ref = plant.part("A_a1", [rho])
        B_ref = plant.part("B_a2", [rho])
        A_c, B_c = vtol_linearise(plant, rho, rig=rig)
        A_t, B_t = vtol_linearise_transition(plant, rho, rig=rig)
        rows.append({
            "rho": float(rho), "V_knots": float(60 + rho / 0.0091),
            "central": {"A_rel": _rel(A_c, A_ref), "B_rel": _rel(B_c, B_ref),
                        "A_max_entry_rel": _max_entry_rel(A_c, A_ref),
                        "B_max_entry_rel": _max_entry_rel(B_c, B_ref)},
            "transition": {"A_rel": _rel(A_t, A_ref), "B_rel": _rel(B_t, B_ref),
                           "A_max_entry_rel": _max_entry_rel(A_t, A_ref),
                           "B_max_entry_rel": _max_entry_rel(B_t, B_ref)},
        })
    return rows


def _input_sequence(t: np.ndarray, nu: int) -> np.ndarray:
    """A fixed, smooth, multi-sine input shape (T, nu) with peak 1 per channel."""
    base = np.stack([np.sin(0.9 * t + 0.5 * k) + 0.5 * np.sin(2.3 * t + k) for k in range(nu)], axis=1)
    return base / np.max(np.abs(base), axis=0, keepdims=True)


def _lpv_zoh_sim(A: np.ndarray, B: np.ndarray, u: np.ndarray, h: float, x0=None) -> np.ndarray:
    """x' = A x + B u with u (T, nu) held over each step h: x (T + 1, n)."""
    n = A.shape[0]
    Ad = scipy.linalg.expm(A * h)
    Bd = _zoh_integral(A, h) @ B
    x = np.zeros((u.shape[0] + 1, n))
    if x0 is not None:
        x[0] = x0
    for k in range(u.shape[0]):
        x[k + 1] = Ad @ x[k] + Bd @ u[k]
    return x


def vtol_trajectory_errors(plant, amplitudes, rho: float = 0.6825, seconds: float = 3.0) -> list[dict]:
    """Same input u(t) = amp * shape(t) (LPV units) through MuJoCo (forces per RK4 stage) and the
    LPV model at frozen rho; relative error max|x_mj - x_lpv| / max|x_lpv| per amplitude."""
    rig = _VtolRig(plant)
    h = rig.model.opt.timestep
    steps = int(round(seconds / h))
    t = np.arange(steps) * h
    shape = _input_sequence(t, 2)
    A = plant.part("A_a1", [rho])
    B = plant.part("B_a2", [rho])
    U0 = float(rho_to_airspeed(rho))
    out = []
    cb = _ForceCallback(rig.iface, rho, U0)
    for amp in amplitudes:
        u = amp * shape
        x_lpv = _lpv_zoh_sim(A, B, u, h)
        mujoco.mj_resetData(rig.model, rig.data)
        rig.iface.set_trim(rig.data, U0)
        x_mj = np.zeros_like(x_lpv)
        x_mj[0] = rig.iface.state(rig.data, U0)[0]
        with cb:
            for k in range(steps):
                cb.u = u[k][None, :]
                mujoco.mj_step(rig.model, rig.data)
                x_mj[k + 1] = rig.iface.state(rig.data, U0)[0]
        err = float(np.max(np.abs(x_mj - x_lpv)) / max(np.max(np.abs(x_lpv)), 1e-300))
        out.append({"amplitude": float(amp), "rel_error": err,
                    "max_abs_state": np.max(np.abs(x_lpv), axis=0).tolist(),
                    "max_pitch_deg": float(np.max(np.abs(x_mj[:, 3])))})
    return out


# ===================================================================== unicycle
class _UnicycleRig:
    def __init__(self):
        self.scene = build_scene("unicycle", 1)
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


def unicycle_linearise(plant, rho1: float, phi: float = 0.3, eps: float = 1e-2,
                       v0: float = 0.0, rig: _UnicycleRig | None = None):
    """Continuous (A, B) of the MuJoCo hand-point kinematics at x = 0, u = (v0, rho1).

    Central differences with a large step eps are exact here: x' is bilinear in (x, u)."""
    rig = rig or _UnicycleRig()
    x0 = np.zeros(2)
    u0 = np.array([v0, rho1])
    A = central_jacobian(lambda x: rig.xidot(x, u0, phi), x0, eps)
    B = central_jacobian(lambda u: rig.xidot(x0, u, phi), u0, eps)
    return A, B


def unicycle_exactness(plant, n_samples: int = 50, rng: np.random.Generator | int | None = 0) -> float:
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


def unicycle_table(plant, rhos) -> list[dict]:
    rig = _UnicycleRig()
    rows = []
    for r in rhos:
        A_ref = plant.part("A_a1", [r, 0.5])
        B_ref = plant.part("B_a2", [r, 0.5])
        A, B = unicycle_linearise(plant, r, rig=rig)
        # A(0) = 0: the relative error is then measured against ||B||
        scale = max(np.linalg.norm(A_ref), np.linalg.norm(B_ref))
        rows.append({"rho1": float(r),
                     "A_rel": float(np.linalg.norm(A - A_ref) / scale),
                     "B_rel": _rel(B, B_ref)})
    return rows


def _rotation_zoh_step(A: np.ndarray, B: np.ndarray, x: np.ndarray, u: np.ndarray, h: float) -> np.ndarray:
    """One exact ZOH step of x' = A x + B u for A = w J, J = [[0, 1], [-1, 0]] (closed form:
    expm(w J h) = cos(wh) I + sin(wh) J, int_0^h expm(w J s) ds = (sin(wh) I + (1 - cos(wh)) J) / w)."""
    w = A[0, 1]
    J = np.array([[0.0, 1.0], [-1.0, 0.0]])
    c, s = np.cos(w * h), np.sin(w * h)
    Ad = c * np.eye(2) + s * J
    if abs(w * h) < 1e-8:
        G = h * np.eye(2) + 0.5 * w * h * h * J
    else:
        G = (s * np.eye(2) + (1 - c) * J) / w
    return Ad @ x + G @ (B @ u)


def unicycle_trajectory_errors(plant, amplitudes, seconds: float = 4.0) -> list[dict]:
    """Same input u(t) = amp * shape(t) through MuJoCo's servo-driven unicycle (physical mode)
    and through (1) the quasi-LPV model with rho1 = u2 (exact up to the servo lag) and (2) the
    frozen linear model at rho1 = 0; relative error of x, starting from x(0) = 0."""
    rig = _UnicycleRig()
    m, d, iface = rig.model, rig.data, rig.iface
    h = m.opt.timestep
    steps = int(round(seconds / h))
    t = np.arange(steps) * h
    shape = _input_sequence(t, 2) * np.array([1.0, 2.0])  # (v peak 1 m/s, omega peak 2 rad/s) per unit amp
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
            x_q[k + 1] = _rotation_zoh_step(plant.part("A_a1", [u[k, 1], 0.5]), Bm, x_q[k], u[k], h)
        x_f = _lpv_zoh_sim(A0, Bm, u, h, x0=x_mj[0])
        # compare the motion (x - x0): the start offset is common and exact
        dm, dq, df = x_mj - x_mj[0], x_q - x_mj[0], x_f - x_mj[0]
        scale = max(np.max(np.abs(dq)), 1e-300)
        out.append({"amplitude": float(amp),
                    "rel_error_quasi_lpv": float(np.max(np.abs(dm - dq)) / scale),
                    "rel_error_frozen_rho1_0": float(np.max(np.abs(dm - df)) / scale)})
    return out


# ===================================================================== report
def report(robot: str, quick: bool = False) -> dict:
    """The full fidelity report of ``robot`` as a JSON-able dict."""
    if robot not in ("unicycle", "vtol"):
        raise ValueError(f"robot: expected 'unicycle' or 'vtol', got {robot!r}")
    plant = lpvctrl.load_plant(robot)
    amps = np.logspace(-3, 1, 5 if quick else 9)
    if robot == "vtol":
        rhos = np.linspace(0.0, 1.0, 3 if quick else 11)
        table = vtol_table(plant, rhos)
        traj = vtol_trajectory_errors(plant, amps, seconds=1.0 if quick else 3.0)
        worst = max(max(r["central"]["A_rel"], r["central"]["B_rel"]) for r in table)
        worst_t = max(max(r["transition"]["A_rel"], r["transition"]["B_rel"]) for r in table)
        summary = {"worst_rel_error_central": worst, "worst_rel_error_transition": worst_t,
                   "target": 1e-3, "meets_target": bool(max(worst, worst_t) < 1e-3)}
    else:
        rhos = np.linspace(-5.0, 5.0, 3 if quick else 11)
        table = unicycle_table(plant, rhos)
        traj = unicycle_trajectory_errors(plant, amps, seconds=1.0 if quick else 4.0)
        worst = max(max(r["A_rel"], r["B_rel"]) for r in table)
        exact = unicycle_exactness(plant, 10 if quick else 50)
        summary = {"worst_rel_error_linearisation": worst,
                   "exactness_residual_random_states": exact, "target": 1e-8,
                   "meets_target": bool(max(worst, exact) < 1e-8)}
    return {"robot": robot, "linearisation": table, "trajectory": traj, "summary": summary,
            "mujoco": mujoco.__version__}




def plot(rep: dict, path: str | Path) -> Path:
    """Two panels: (a) linearisation error over rho, (b) trajectory error over input amplitude."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    tab = rep["linearisation"]
    if rep["robot"] == "vtol":
        r = [x["rho"] for x in tab]
        for meth, mk in (("central", "o-"), ("transition", "s--")):
            ax1.semilogy(r, [x[meth]["A_rel"] for x in tab], mk, label=f"A ({meth})")
            ax1.semilogy(r, [x[meth]["B_rel"] for x in tab], mk, label=f"B ({meth})", alpha=0.7)
        ax1.axhline(1e-3, color="k", lw=0.8, ls=":", label="target 1e-3")
        ax1.set_xlabel("rho")
    else:
        r = [x["rho1"] for x in tab]
        ax1.semilogy(r, [max(x["A_rel"], 1e-17) for x in tab], "o-", label="A")
        ax1.semilogy(r, [max(x["B_rel"], 1e-17) for x in tab], "s--", label="B")
        ax1.set_xlabel("rho1 (yaw rate, rad/s)")
    ax1.set_ylabel("relative error vs LPV")
    ax1.set_title("(a) MuJoCo linearisation vs A(rho), B(rho)")
    ax1.legend(fontsize=7)
    tr = rep["trajectory"]
    a = [x["amplitude"] for x in tr]
    if rep["robot"] == "vtol":
        ax2.loglog(a, [x["rel_error"] for x in tr], "o-", label="MuJoCo vs LPV (frozen rho)")
        ax2.set_xlabel("input amplitude (LPV units)")
    else:
        ax2.loglog(a, [x["rel_error_quasi_lpv"] for x in tr], "o-", label="quasi-LPV (rho1 = u2)")
        ax2.loglog(a, [x["rel_error_frozen_rho1_0"] for x in tr], "s--", label="frozen rho1 = 0")
        ax2.set_xlabel("input amplitude (x 1 m/s, x 2 rad/s)")
    ax2.set_ylabel("max |x_mj - x_lpv| / max |x_lpv|")
    ax2.set_title("(b) same input through both")
    ax2.legend(fontsize=7)
    fig.suptitle(f"LPV fidelity: {rep['robot']}")
    fig.tight_layout()
    return lpvctrl.save_figure(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.fidelity", description=__doc__.splitlines()[0])
    ap.add_argument("robot", choices=["unicycle", "vtol"])
    ap.add_argument("--out", required=True, help="JSON report path")
    ap.add_argument("--plot", default=None, help="PNG path (default renders/fidelity_ROBOT.png)")
    ap.add_argument("--quick", action="store_true", help="coarse grid, short horizon")
    args = ap.parse_args(argv)
    rep = report(args.robot, quick=args.quick)
    out = lpvctrl.write_json_atomic(rep, args.out)
    png = plot(rep, args.plot or Path("renders") / f"fidelity_{args.robot}.png")
    s = rep["summary"]
    print(f"{args.robot}: " + ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}"
                                         for k, v in s.items()))
    print(f"wrote {out} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
