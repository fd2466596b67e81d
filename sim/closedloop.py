"""Physics closed loop: MuJoCo + per-agent distributed controller + delayed neighbour exchange.

One loop for every registered robot (:mod:`sim.robots`). Every control period T_c = k h (k an
integer, checked) each agent i
    1. measures y_i and its scheduling parameter rho_i from the physics,
    2. receives its neighbours' controller states delayed by tau(rho(t)) from the one history
       buffer (``lpvctrl.DelayBuffer``; the j = i term is its own delayed state),
    3. computes u_i = Ca x_k,i + sum_j P^sigma_ij Cb x_k,j(t - tau) + Da y_i,
    4. advances x_k,i' = Ma x_k,i + sum_j P^sigma_ij Mb x_k,j(t - tau) + Ba y_i over T_c (RK4,
       neighbour term and y held),
then the physics takes k steps of h. sigma(t) is an ``lpvctrl.signals.Switching`` (default: the
paper's switching (46)/(52), redrawn every ``switch_period`` seconds), the same object the network
simulator takes; the run records the switching as applied on the control grid.

Each robot's scenario (``Robot.scenario``) is the population the loop drives (:class:`Agents`).

``python -m sim.closedloop ROBOT [--controller FILE.json] [--agents N] [--seconds T]
[--out FILE.json] [--rerun FILE.rrd]`` prints and writes the consensus-error summary (and a
rerun recording of the run, :mod:`sim.recording`).
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # entry point: choose the GL backend before MuJoCo loads
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sim._cli import require_gl

    require_gl("python -m sim.closedloop")  # an unavailable backend: one line and exit 2, not a traceback

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import lpvctrl  # noqa: E402

from ._cli import check_output, entry_point  # noqa: E402
from .metrics import consensus_error, disagreement  # noqa: E402
from .scenes import Scene  # noqa: E402

__all__ = [
    "control_substeps", "pattern_family", "default_switching", "SchedulingMonitor", "Trajectory",
    "Agents", "simulate", "run_scenario", "consensus_summary", "load_controller_for", "main",
]


def control_substeps(control_dt: float, physics_dt: float) -> int:
    """k = control_dt / physics_dt, which must be a positive integer (within 1e-9 relative)."""
    if not (control_dt > 0 and math.isfinite(control_dt)):
        raise ValueError(f"control_dt: expected a positive number of seconds, got {control_dt!r}")
    ratio = control_dt / physics_dt
    k = int(round(ratio))
    if k < 1 or abs(ratio - k) > 1e-9 * max(1.0, ratio):
        raise ValueError(
            f"control_dt: expected an integer multiple of the physics timestep {physics_dt!r} s, "
            f"got {control_dt!r} s (ratio {ratio:.6g}); use e.g. {max(k, 1) * physics_dt!r}"
        )
    return k


def pattern_family(plant, n_agents: int) -> np.ndarray:
    """Switching family (m, N, N): the plant's own patterns when N matches, else the circulants
    (45) with sigma = 1 and 2 (sigma = 1 only for N = 3, 4), eigenvalues in [0, 2] for any N."""
    if n_agents < 2:
        raise ValueError(f"n_agents: expected at least 2 agents, got {n_agents}")
    if plant.patterns.N == n_agents:
        return np.asarray(plant.patterns.matrices)
    if n_agents == 2:
        return np.array([[[1.0, -1.0], [-1.0, 1.0]]])
    sigmas = [s for s in (1, 2) if s <= (n_agents - 1) // 2]
    return np.stack([lpvctrl.circulant(n_agents, s) for s in sigmas])


def default_switching(m: int, seconds: float, switch_period: float = 1.0, rng=None):
    """The paper's switching (46) (m = 2) / (52) (m = 3), uniform for other m, redrawn every
    ``switch_period`` s over ``seconds``: an ``lpvctrl.signals.Switching``."""
    return lpvctrl.signals.paper_switching(m, switch_period, seconds, rng=rng)


@dataclass
class SchedulingMonitor:
    """Counts control periods in which a measured scheduling parameter leaves the design box
    [lower, upper] or its rate bound |rho'| <= rate (e.g. the unicycle's rho1: [-5, 5] and 5)."""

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


@dataclass
class Trajectory:
    """A finished closed-loop run, sampled every control period, in the network simulator's
    layout (time first, per agent): t: (T,); x: (T, N, n) LPV state; u: (T, N, nu);
    rho: (T, N, s) per agent; sigma: (T,) topology index; tau: (T,); qpos: (T, nq) for rendering;
    positions: (T, N, 3) agent marker positions; patterns: (m, N, N); switching: the
    ``lpvctrl.signals.Switching`` as applied on the control grid; monitor: report of the
    measured scheduling parameter against its box and rate bound.
    """

    robot: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    rho: np.ndarray
    sigma: np.ndarray
    tau: np.ndarray
    qpos: np.ndarray
    positions: np.ndarray
    patterns: np.ndarray
    control_dt: float
    physics_dt: float
    wall_s: float = 0.0
    monitor: dict = field(default_factory=dict)
    events: dict = field(default_factory=dict)
    switching: object = None

    @property
    def n_agents(self) -> int:
        return self.x.shape[1]

    def consensus_error(self) -> np.ndarray:
        """:func:`sim.metrics.consensus_error` of x: (T,)."""
        return consensus_error(self.x)

    def disagreement(self) -> np.ndarray:
        """:func:`sim.metrics.disagreement` of x: (T,)."""
        return disagreement(self.x)


class Agents:
    """What the loop needs from a robot population (a robot's scenario implements it).

    robot: registry name; n: N; scene, model: the assembled scene; nu, ny: sizes;
    monitor: a :class:`SchedulingMonitor` or None.
    """

    robot: str
    n: int
    scene: Scene
    model: mujoco.MjModel
    nu: int
    ny: int
    monitor = None

    def reset(self, data: mujoco.MjData, rng: np.random.Generator) -> None: ...
    def measure(self, data, t) -> tuple[np.ndarray, np.ndarray]: ...  # x (N, n), y (N, ny)
    def scheduling(self, data, t) -> tuple[np.ndarray, np.ndarray]: ...  # rho_i (N, s), rho_delay (s,)
    def actuate(self, data, t, u) -> None: ...
    def physics_substep(self, data, t) -> None: ...
    def after_control(self, data, t, control_dt) -> None: ...
    def positions(self, data) -> np.ndarray: ...  # (N, 3)

    def events(self) -> dict:
        return {}


def _rk4_linear(Ma, x, f, h):
    """RK4 of x' = Ma x + f over h with f held; Ma (N, n, n), x, f (N, n)."""
    def rhs(z):
        return np.einsum("nij,nj->ni", Ma, z) + f
    k1 = rhs(x)
    k2 = rhs(x + 0.5 * h * k1)
    k3 = rhs(x + 0.5 * h * k2)
    k4 = rhs(x + h * k3)
    return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate(agents: Agents, controller, plant, seconds: float, control_dt: float = 0.01,
             switch_period: float = 1.0, rng: np.random.Generator | int | None = 0,
             patterns: np.ndarray | None = None, switching=None, progress: bool = False) -> Trajectory:
    """Run the closed loop for ``seconds`` and return the :class:`Trajectory`.

    controller: an ``lpvctrl.Controller`` for ``plant``; patterns: (m, N, N) switching family
    (default :func:`pattern_family`); switching: an ``lpvctrl.signals.Switching`` over that family
    (default :func:`default_switching` with ``switch_period``, drawn from ``rng``), sampled at
    each control instant; rng: seed or Generator (same seed, same run).
    """
    import time

    controller.check_plant(plant)
    if controller.plant_name != plant.name:
        raise ValueError(f"controller: designed for plant {controller.plant_name!r}, "
                         f"expected one for {plant.name!r}")
    rng = np.random.default_rng(rng)
    model = agents.model
    N = agents.n
    h = model.opt.timestep
    k = control_substeps(control_dt, h)
    if not seconds > 0:
        raise ValueError(f"seconds: expected a positive duration, got {seconds!r}")
    pats = pattern_family(plant, N) if patterns is None else np.asarray(patterns, dtype=float)
    if pats.ndim != 3 or pats.shape[1:] != (N, N):
        raise ValueError(f"patterns: expected shape (m, {N}, {N}), got {pats.shape}")
    if switching is None:
        switching = default_switching(pats.shape[0], seconds, switch_period, rng)
    switching.check_family(pats.shape[0])
    steps = int(round(seconds / control_dt))
    n = controller.n
    data = mujoco.MjData(model)
    agents.reset(data, rng)
    buf = lpvctrl.DelayBuffer(N, n, history=plant.delay.tau_bar + 4 * control_dt, dt=control_dt)
    buf.set_history(np.zeros((N, n)))
    xk = np.zeros((N, n))
    T = steps + 1
    out_t = np.arange(T) * control_dt
    # a switch at a multiple of the control period takes effect at that tick (float-safe)
    sig_grid = np.asarray(switching.sigma(out_t + 1e-9 * control_dt), dtype=int).reshape(T)
    out_x = np.zeros((T, N, n))
    out_u = np.zeros((T, N, controller.nu))
    out_rho = np.zeros((T, N, plant.s))
    out_tau = np.zeros(T)
    out_q = np.zeros((T, model.nq))
    out_p = np.zeros((T, N, 3))
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=steps, desc=f"physics {agents.robot} x{N}", unit="tick", leave=False)
    wall0 = time.perf_counter()
    for s in range(T):
        t = out_t[s]
        sigma = sig_grid[s]
        x, y = agents.measure(data, t)
        rho_i, rho_delay = agents.scheduling(data, t)
        tau = float(plant.delay.tau(rho_delay))
        buf.push(t, xk)
        xd = buf.at(t - tau)
        nb = pats[sigma] @ xd
        g = controller.at_many(rho_i)
        u = (np.einsum("nij,nj->ni", g["Ca"], xk) + np.einsum("nij,nj->ni", g["Cb"], nb)
             + np.einsum("nij,nj->ni", g["Da"], y))
        out_x[s], out_u[s], out_rho[s] = x, u, rho_i
        out_tau[s], out_q[s], out_p[s] = tau, data.qpos, agents.positions(data)
        if not np.all(np.isfinite(u)):
            raise FloatingPointError(f"closed loop diverged at t = {t:.3f} s (non-finite input)")
        if s == steps:
            break
        f = np.einsum("nij,nj->ni", g["Mb"], nb) + np.einsum("nij,nj->ni", g["Ba"], y)
        xk = _rk4_linear(g["Ma"], xk, f, control_dt)
        agents.actuate(data, t, u)
        for j in range(k):
            agents.physics_substep(data, t + j * h)
            mujoco.mj_step(model, data)
        agents.after_control(data, t + control_dt, control_dt)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - wall0
    warn = {mujoco.mjtWarning(i).name: int(data.warning[i].number)
            for i in range(len(data.warning)) if data.warning[i].number}
    if warn:
        raise RuntimeError(f"MuJoCo warnings during the closed loop: {warn}")
    mon = agents.monitor.report() if agents.monitor is not None else {}
    idx = np.concatenate([[0], np.flatnonzero(np.diff(sig_grid)) + 1])
    applied = lpvctrl.signals.explicit_switching(out_t[idx], sig_grid[idx], pats.shape[0])
    return Trajectory(robot=agents.robot, t=out_t, x=out_x, u=out_u, rho=out_rho, sigma=sig_grid,
                      tau=out_tau, qpos=out_q, positions=out_p, patterns=pats, control_dt=control_dt,
                      physics_dt=h, wall_s=wall, monitor=mon, events=agents.events(), switching=applied)


_SIM_KEYS = ("control_dt", "switch_period", "progress", "patterns", "switching")


def run_scenario(robot, controller, n_agents: int | None = None, seconds: float | None = None,
                 rng=0, plant=None, **kw) -> Trajectory:
    """Robot ``robot``'s scenario (``Robot.scenario``) with N agents for ``seconds`` (defaults:
    the robot's). Keywords of :func:`simulate` go there, the rest to the scenario."""
    from .robots import get

    r = get(robot)
    plant = lpvctrl.load_plant(r.plant) if plant is None else plant
    sim_kw = {k: kw.pop(k) for k in _SIM_KEYS if k in kw}
    agents = r.scenario(int(n_agents or r.default("agents")), plant, **kw)
    return simulate(agents, controller, plant, float(seconds or r.default("seconds")), rng=rng, **sim_kw)


def consensus_summary(traj: Trajectory, after: float) -> dict:
    """Consensus error figures: peak after ``after`` s, final value, settling time (from the peak
    to the last time e > final + 5 % (peak - final)), time series decimated to 0.1 s."""
    e = traj.consensus_error()
    dis = traj.disagreement()
    sel = traj.t >= min(after, traj.t[-1])
    peak = float(e[sel].max())
    i_peak = int(np.flatnonzero(sel)[0] + np.argmax(e[sel]))
    above = np.flatnonzero(e > e[-1] + 0.05 * (peak - e[-1]))
    settle = float(traj.t[above[-1]] - traj.t[i_peak]) if above.size and above[-1] > i_peak else 0.0
    stride = max(1, int(round(0.1 / traj.control_dt)))
    return {
        "robot": traj.robot, "n_agents": traj.n_agents, "seconds": float(traj.t[-1]),
        "initial": float(e[0]), "peak_after_disturbance": peak, "t_peak": float(traj.t[i_peak]),
        "final": float(e[-1]), "final_disagreement": float(dis[-1]),
        "settling_time_5pct": settle, "switches": int(np.count_nonzero(np.diff(traj.sigma))),
        "realtime_factor": float(traj.t[-1] / traj.wall_s) if traj.wall_s else None,
        "scheduling_monitor": traj.monitor, "events": traj.events,
        "series": {"t": traj.t[::stride].round(4).tolist(), "consensus_error": e[::stride].tolist(),
                   "disagreement": dis[::stride].tolist()},
    }


def summarize(traj: Trajectory) -> dict:
    """:func:`consensus_summary` after the robot's disturbance start."""
    from .robots import get

    return consensus_summary(traj, after=get(traj.robot).disturbance_start(traj.events))


def load_controller_for(robot, path: str | Path | None):
    """The controller from ``path`` (or the published gains of the robot's plant when None),
    checked against the robot's plant: a controller for another plant is a clear error."""
    from .robots import get

    r = get(robot)
    plant = lpvctrl.load_plant(r.plant)
    ctrl = lpvctrl.published_controller(plant.name) if path is None else lpvctrl.load_controller(path)
    if ctrl.plant_name != plant.name:
        raise ValueError(f"controller file {path}: designed for plant {ctrl.plant_name!r}, "
                         f"expected a controller for {r.name!r} (plant {plant.name!r})")
    ctrl.check_plant(plant)
    return ctrl, plant


@entry_point("sim.closedloop")
def main(argv=None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from .robots import names

    ap = argparse.ArgumentParser(prog="python -m sim.closedloop",
                                 description="Physics closed loop with the distributed controller")
    ap.add_argument("robot", choices=names(), help="a registered robot (e.g. unicycle)")
    ap.add_argument("--controller", default=None, help="controller JSON (default: published gains)")
    ap.add_argument("--agents", type=int, default=None, help="number of agents (default: the robot's)")
    ap.add_argument("--seconds", type=float, default=None, help="duration (default: the robot's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the consensus summary JSON here")
    ap.add_argument("--rerun", default=None, metavar="FILE.rrd", help="write a rerun recording of the run")
    args = ap.parse_args(argv)
    if args.agents is not None and args.agents < 2:
        ap.error(f"--agents: expected at least 2 agents, got {args.agents}")
    if args.seconds is not None and not args.seconds > 0:
        ap.error(f"--seconds: expected a positive duration, got {args.seconds}")
    if args.out:
        check_output(args.out, ".json")
    if args.rerun:
        check_output(args.rerun, ".rrd", "--rerun")
    ctrl, plant = load_controller_for(args.robot, args.controller)
    traj = run_scenario(args.robot, ctrl, args.agents, args.seconds, rng=args.seed, plant=plant, progress=True)
    summ = summarize(traj)
    keys = ("initial", "peak_after_disturbance", "t_peak", "final", "final_disagreement",
            "settling_time_5pct", "switches", "realtime_factor")
    print(f"{args.robot} x{traj.n_agents}: " + ", ".join(f"{k} = {summ[k]:.4g}" for k in keys))
    if summ["scheduling_monitor"]:
        print("scheduling monitor:", summ["scheduling_monitor"])
    if args.out:
        lpvctrl.write_json_atomic(summ, args.out)
        print(f"wrote {args.out}")
    if args.rerun:
        from .recording import write_physics_recording
        from .scenes import build_scene

        write_physics_recording(traj, build_scene(args.robot, traj.n_agents).model, args.rerun, plant=plant)
        print(f"wrote {args.rerun}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
