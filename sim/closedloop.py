"""Physics closed loop: MuJoCo + per-agent distributed controller + delayed neighbour exchange.

One loop for every registered robot (:mod:`sim.robots`). Every control period T_c = k h (k an
integer, checked) each agent i
    1. measures y_i and its scheduling parameter rho_i from the physics,
    2. receives its neighbours' controller states through the exchange (:mod:`sim.exchange`):
       sampled every h_s with transport delay tau(rho_bar), optional whole-round losses and
       jitter, the newest delivered round held (the j = i term is its own state from the same
       round); or, with ``exchange=None``, the idealised x_k(t - tau(rho(t))) of the first round,
    3. computes u_i = Ca x_k,i + sum_j P^sigma_ij Cb x_k,j(t - tau) + Da y_i,
    4. advances x_k,i' = Ma x_k,i + sum_j P^sigma_ij Mb x_k,j(t - tau) + Ba y_i over T_c (RK4,
       neighbour term and y held),
then the physics takes k steps of h. sigma(t) is an ``lpvctrl.signals.Switching`` (default: the
paper's switching (46)/(52), redrawn every ``switch_period`` seconds), the same object the network
simulator takes; the run records the switching as applied on the control grid.

Each robot's scenario (``Robot.scenario``) is the population the loop drives (:class:`Agents`).
Every run is watched by the envelope monitor (:mod:`sim.envelope`): per control period, each
agent's rho_i, its rate, the mismatch against the formation's common rho_bar, and the age of the
neighbour sample in use, against what the controller's certificate covers. The Trajectory
carries ``envelope`` (the summary) and ``envelope_series`` (per period: ``inside`` (T,) bool,
``violations`` (T, q) bool, ``names`` (q,)), and ``not_covered``: the parts of the run no
certificate covers yet, each with its size.

``python -m sim.closedloop ROBOT [--controller FILE.json | --published] [--agents N]
[--seconds T] [--exchange-period H] [--packet-loss P --max-losses K] [--jitter J]
[--push FORCE_N | --gust SPEED] [--out FILE.json] [--rerun FILE.rrd]`` prints and writes the
summary (and a rerun recording of the run, :mod:`sim.recording`); without ``--controller`` it
runs the robot's physical, certified controller (``Robot.physical_plant``, synthesised through
the one cache).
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
    "Agents", "Signals", "simulate", "run_scenario", "consensus_summary", "load_controller_for",
    "physical_controller", "run_label", "uncovered_actuation", "main",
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
    rho: (T, N, s) per agent (each plant's own rho_i); sigma: (T,) topology index; tau: (T,) the
    transport delay tau(rho_bar); age: (T,) the age of the neighbour sample in use (transport +
    hold); qpos: (T, nq) for rendering;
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
    #: the envelope monitor's summary (sim.envelope.EnvelopeMonitor.report)
    envelope: dict = field(default_factory=dict)
    #: per control period: "inside" (T,) bool, "violations" (T, q) bool, "names" (q,)
    envelope_series: dict = field(default_factory=dict)
    #: (T, s) the common scheduling signal rho_bar; (T,) age of the neighbour sample in use
    rho_bar: np.ndarray | None = None
    age: np.ndarray | None = None
    exchange: dict = field(default_factory=dict)
    #: parts of the run the certificate does not cover, each with its measured size
    not_covered: dict = field(default_factory=dict)

    @property
    def n_agents(self) -> int:
        return self.x.shape[1]

    def consensus_error(self) -> np.ndarray:
        """:func:`sim.metrics.consensus_error` of x: (T,)."""
        return consensus_error(self.x)

    def disagreement(self) -> np.ndarray:
        """:func:`sim.metrics.disagreement` of x: (T,)."""
        return disagreement(self.x)


@dataclass
class Signals:
    """The scheduling signals of one control period: plant (N, s) each plant's own rho_i (what
    the rigid body does); controller (N, s) what each controller is scheduled on; common (s,) the
    formation's common rho_bar (the certificate's trajectory); delay (s,) what the transport
    delay tau(rho) is evaluated at."""

    plant: np.ndarray
    controller: np.ndarray
    common: np.ndarray
    delay: np.ndarray


class Agents:
    """What the loop needs from a robot population (a robot's scenario implements it).

    robot: registry name; n: N; scene, model: the assembled scene; nu, ny: sizes;
    monitor: a :class:`SchedulingMonitor` or None (kept for old scenarios; the loop's own
    envelope monitor needs :meth:`signals`).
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

    def signals(self, data, t) -> Signals:
        """Default from :meth:`scheduling`: the controllers run on each agent's rho_i (their own
        measurement), the common signal is the delay's rho."""
        rho_i, rho_delay = self.scheduling(data, t)
        return Signals(rho_i, rho_i, np.asarray(rho_delay, float), np.asarray(rho_delay, float))

    def uncovered(self) -> dict:
        """Measured sizes of what the LPV model leaves out (servo lag, saturation, ...)."""
        return {}

    # a scenario with input limits of its own may define demand() -> float: max |command| / limit
    # of the last command (> 1: saturated); the loop checks it with MuJoCo's ctrlrange limits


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
             patterns: np.ndarray | None = None, switching=None, progress: bool = False,
             exchange=None, coverage: dict | None = None) -> Trajectory:
    """Run the closed loop for ``seconds`` and return the :class:`Trajectory`.

    exchange: an ``lpvctrl.signals.SampledExchange`` (:func:`sim.exchange.exchange_profile`;
    with ``transport=None`` each round's transport delay is the plant's tau(rho_bar) at its send
    time), or None for the idealised continuous exchange; coverage: what the controller's
    certificate covers (default :func:`sim.envelope.coverage_of`), checked every period.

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
    from .envelope import EnvelopeMonitor, coverage_of
    from .exchange import ContinuousExchange, PhysicsExchange

    cov = coverage_of(controller, plant) if coverage is None else coverage
    if "actuators" not in cov:  # what the plant says of the rig's actuators (the monitor checks the rig against it)
        lag = getattr(agents, "lag", None)
        cov = dict(cov, actuators=(f"first-order lag {lag:g} s in the plant" if lag is not None
                                   else getattr(agents, "actuator_coverage", None) or "not modelled"))
    # range-limited actuators: MuJoCo clamps ctrl to ctrlrange; a clamped input is not the controller's u
    lim = np.flatnonzero(model.actuator_ctrllimited.astype(bool))
    c_lo, c_hi = model.actuator_ctrlrange[lim, 0], model.actuator_ctrlrange[lim, 1]
    c_scale = np.maximum(np.abs(c_lo), np.abs(c_hi))
    has_demand = lim.size > 0 or hasattr(agents, "demand")
    extra = {"actuator_demand": 1.0} if has_demand else {}
    if float(cov.get("hold") or 0.0) > 0:  # a certificate for a hold covers control periods up to it
        extra["control_period"] = float(cov["hold"])
    lag = getattr(agents, "lag", None)  # the actuator time constant the plant models: the rig's must not exceed it
    act_tc = float(agents.actuator_time_constant()) if (lag is not None and hasattr(agents, "actuator_time_constant")) \
        else None
    if act_tc is not None:
        extra["actuator_time_constant"] = float(lag)
    monitor = EnvelopeMonitor(cov, control_dt, extra=extra or None)
    demand = 0.0
    if exchange is None:
        link = ContinuousExchange(control_dt, N, n, plant.delay.tau_bar)
    else:
        link = PhysicsExchange(exchange, control_dt, seconds, N, n)
    xk = np.zeros((N, n))
    T = steps + 1
    out_t = np.arange(T) * control_dt
    # a switch at a multiple of the control period takes effect at that tick (float-safe)
    sig_grid = np.asarray(switching.sigma(out_t + 1e-9 * control_dt), dtype=int).reshape(T)
    out_x = np.zeros((T, N, n))
    out_u = np.zeros((T, N, controller.nu))
    out_rho = np.zeros((T, N, plant.s))
    out_tau = np.zeros(T)
    out_age = np.zeros(T)
    out_rbar = np.zeros((T, plant.s))
    du_max = np.zeros(controller.nu)
    u_prev = None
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
        sig = agents.signals(data, t)
        tau = float(plant.delay.tau(sig.delay))
        xd, _ = link.step(t, xk, tau)
        age = link.last_age_sup  # the age of what is held until the next tick, at its oldest
        nb = pats[sigma] @ xd
        g = controller.at_many(sig.controller)
        u = (np.einsum("nij,nj->ni", g["Ca"], xk) + np.einsum("nij,nj->ni", g["Cb"], nb)
             + np.einsum("nij,nj->ni", g["Da"], y))
        monitor.update(t, sig.plant, sig.controller, sig.common, age,
                       {"actuator_demand": demand, "control_period": control_dt,
                        "actuator_time_constant": act_tc or 0.0})
        if u_prev is not None:
            du_max = np.maximum(du_max, np.max(np.abs(u - u_prev), axis=0))
        u_prev = u
        out_x[s], out_u[s], out_rho[s] = x, u, sig.plant
        out_tau[s], out_q[s], out_p[s] = tau, data.qpos, agents.positions(data)
        out_age[s], out_rbar[s] = age, sig.common
        if not np.all(np.isfinite(u)):
            raise FloatingPointError(f"closed loop diverged at t = {t:.3f} s (non-finite input)")
        if s == steps:
            break
        f = np.einsum("nij,nj->ni", g["Mb"], nb) + np.einsum("nij,nj->ni", g["Ba"], y)
        xk = _rk4_linear(g["Ma"], xk, f, control_dt)
        agents.actuate(data, t, u)
        if lim.size:  # how far past its range each limited actuator is driven (1 = at the limit)
            c = data.ctrl[lim]
            demand = float(np.max(np.where(c >= 0, c / np.where(c_hi > 0, c_hi, c_scale),
                                           c / np.where(c_lo < 0, c_lo, -c_scale))))
        if hasattr(agents, "demand"):  # the scenario's own input limits (e.g. a yaw-rate limit)
            demand = max(demand, float(agents.demand()))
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
    ser = monitor.series()
    env = monitor.report()
    umax = np.max(np.abs(out_u), axis=(0, 1))
    hold_cov = float(cov.get("hold") or 0.0)
    hold_info = {"hold_s": float(control_dt), "certified_hold_s": hold_cov,
                 "largest_jump_of_u_between_ticks": du_max.tolist(), "largest_abs_u": umax.tolist()}
    uncovered = {}
    if hold_cov < control_dt * (1 - 1e-9):
        uncovered["controller_hold_on_u"] = {
            "what": "each controller computes u at its ticks and holds it for one control period (zero-order "
                    "hold); the certificate covers a hold of " + (f"{hold_cov:g} s" if hold_cov else "0 s (the "
                                                                 "continuous-time controller (12)-(14))"),
            **hold_info}
    uncovered.update(agents.uncovered())
    env["covered"] = dict(env.get("covered") or {}, **({"controller_hold_on_u": hold_info}
                                                      if "controller_hold_on_u" not in uncovered else {}))
    return Trajectory(robot=agents.robot, t=out_t, x=out_x, u=out_u, rho=out_rho, sigma=sig_grid,
                      tau=out_tau, qpos=out_q, positions=out_p, patterns=pats, control_dt=control_dt,
                      physics_dt=h, wall_s=wall, monitor=mon, events=agents.events(), switching=applied,
                      envelope=env, envelope_series={k: ser[k] for k in ("inside", "violations", "names")},
                      rho_bar=out_rbar, age=out_age, exchange=link.as_dict(), not_covered=uncovered)


_SIM_KEYS = ("control_dt", "switch_period", "progress", "patterns", "switching", "exchange", "coverage")


def run_scenario(robot, controller, n_agents: int | None = None, seconds: float | None = None,
                 rng=0, plant=None, **kw) -> Trajectory:
    """Robot ``robot``'s scenario (``Robot.scenario``) with N agents for ``seconds`` (defaults:
    the robot's). Keywords of :func:`simulate` go there, the rest to the scenario. With the
    robot's physical plant and no ``exchange`` given, the exchange is
    :func:`sim.exchange.default_exchange` (the one its certificate's tau_bar is sized for)."""
    from .robots import get

    r = get(robot)
    plant = lpvctrl.load_plant(r.plant) if plant is None else plant
    sim_kw = {k: kw.pop(k) for k in _SIM_KEYS if k in kw}
    if "exchange" not in sim_kw and plant.name == getattr(r, "physical_plant", None):
        # the physical plant's tau_bar is the age of this exchange: use it unless told otherwise
        from .exchange import default_exchange

        sim_kw["exchange"] = default_exchange(rng if isinstance(rng, int) else 0)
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
    ser = traj.envelope_series or {}
    env_series = {}
    if ser:
        env_series = {"inside": np.asarray(ser["inside"])[::stride].tolist(),
                      "left": [[ser["names"][k] for k in np.flatnonzero(row)]
                               for row in np.asarray(ser["violations"])[::stride]]}
    return {
        "robot": traj.robot, "n_agents": traj.n_agents, "seconds": float(traj.t[-1]),
        "initial": float(e[0]), "peak_after_disturbance": peak, "t_peak": float(traj.t[i_peak]),
        "final": float(e[-1]), "final_disagreement": float(dis[-1]),
        "settling_time_5pct": settle, "switches": int(np.count_nonzero(np.diff(traj.sigma))),
        "realtime_factor": float(traj.t[-1] / traj.wall_s) if traj.wall_s else None,
        "scheduling_monitor": traj.monitor, "events": traj.events,
        "envelope": traj.envelope, "exchange": traj.exchange, "not_covered": traj.not_covered,
        "series": {"t": traj.t[::stride].round(4).tolist(), "consensus_error": e[::stride].tolist(),
                   "disagreement": dis[::stride].tolist(),
                   "rho": traj.rho[::stride].tolist(),  # (T, N, s): each agent's own rho_i
                   "rho_bar": None if traj.rho_bar is None else traj.rho_bar[::stride].tolist(),
                   "age": None if traj.age is None else traj.age[::stride].tolist(),
                   "envelope": env_series},
    }


def summarize(traj: Trajectory, fidelity_dir: str | Path = "renders") -> dict:
    """:func:`consensus_summary` after the robot's disturbance start, with the fidelity report's
    summary (``<fidelity_dir>/fidelity_<robot>.json`` when it exists) cited under
    ``not_covered["state_outside_the_lpv_model"]``."""
    import json

    from .robots import get

    summ = consensus_summary(traj, after=get(traj.robot).disturbance_start(traj.events))
    path = Path(fidelity_dir) / f"fidelity_{traj.robot}.json"
    rep = None
    if path.is_file():
        try:
            d = json.loads(path.read_text())
            rep = {"summary": d.get("summary"), "trajectory": d.get("trajectory")}
        except (ValueError, OSError):
            rep = None
    summ["not_covered"] = dict(summ.get("not_covered") or {}, state_outside_the_lpv_model={
        "what": "the rigid body's departure from the LPV model it is certified on (linearisation and trajectory "
                "errors against MuJoCo, by input amplitude): measured by the fidelity report, not covered",
        "fidelity_report": str(path), "command": f"python -m sim.fidelity {traj.robot}", "report": rep})
    return summ


def load_controller_for(robot, path: str | Path | None):
    """The controller from ``path`` (or the published gains of the robot's plant when None),
    checked against the robot's plant (its paper plant or its physical plant): a controller for
    another plant is a clear error."""
    from .robots import get

    r = get(robot)
    plant = lpvctrl.load_plant(r.plant)
    ctrl = lpvctrl.published_controller(plant.name) if path is None else lpvctrl.load_controller(path)
    phys = physical_plant_source(r.name)
    if phys and ctrl.plant_name == lpvctrl.load_plant(phys).name:
        plant = lpvctrl.load_plant(phys)
    if ctrl.plant_name != plant.name:
        raise ValueError(f"controller file {path}: designed for plant {ctrl.plant_name!r}, "
                         f"expected a controller for {r.name!r} (plant {plant.name!r}"
                         + (f" or {phys!r})" if phys else ")"))
    ctrl.check_plant(plant)
    return ctrl, plant


def physical_plant_source(robot) -> str | None:
    """What lpvctrl.load_plant / cached_synthesis take for the robot's physical plant: its file
    (``Robot.physical_plant_file``, for a plant that is not one of lpvctrl's named examples) or
    its name (``Robot.physical_plant``); None without one."""
    from .robots import get

    r = get(robot)
    return getattr(r, "physical_plant_file", None) or getattr(r, "physical_plant", None)


#: options of a physical certificate that synthesize() does not take: certified after it
_CERT_ONLY = ("mismatch", "controller_rho")


def physical_controller(robot, cache_dir=None, progress: bool = False):
    """(controller, plant) of the robot's physical plant (``Robot.physical_plant``), synthesised
    and certified through the one cache (``lpvctrl.cached_synthesis``, default renders/cache)
    with the robot's ``physical_synthesis`` options.

    Options the synthesis does not take (``mismatch``, ``controller_rho``: MATH §9.3) are
    certified after it with ``lpvctrl.certify`` (whole box, the same delay_rate); that
    certificate, its coverage and its gamma (the guarantee for the physical run) replace the
    synthesis certificate in the controller's info (the latter kept as
    ``info["certificate_synthesis"]``); it is cached beside the controller, keyed by the
    controller's cache key and those options, and re-done when either changes.
    """
    import dataclasses
    import hashlib
    import inspect
    import json

    from .robots import get

    r = get(robot)
    name = physical_plant_source(r.name)
    if not name:
        raise ValueError(f"robot {r.name!r}: no physical plant (Robot.physical_plant); pass --controller")
    opts = dict(getattr(r, "physical_synthesis", {"mode": "vertex"}))
    post = {k: opts.pop(k) for k in _CERT_ONLY if k in opts}
    known = inspect.signature(lpvctrl.synthesize).parameters
    for k in sorted(k for k in opts if k not in known):  # what this library cannot do: not claimed
        print(f"physical controller: synthesis option {k}={opts.pop(k)!r} not available here; "
              "the envelope monitor checks what the certificate does cover", file=sys.stderr)
    ctrl, _, _ = lpvctrl.cached_synthesis(name, cache_dir, progress=progress, **opts)
    plant = lpvctrl.load_plant(name)
    if not post or not any(np.atleast_1d(post.get("mismatch", [0.0]))):
        return ctrl, plant
    from lpvctrl.synth.cache import default_cache_dir

    cert_opts = {"delay_rate": opts.get("delay_rate", "grad"), "region": "box", **post}
    if opts.get("hold"):
        cert_opts["hold"] = float(opts["hold"])  # part of the key: a certificate for another hold is not this one
    key = hashlib.sha256(json.dumps([ctrl.info.get("cache_key"), cert_opts], sort_keys=True,
                                    default=str).encode()).hexdigest()[:12]
    path = Path(default_cache_dir() if cache_dir is None else cache_dir) / f"{plant.name}-cert-{key}.json"
    cert = None
    if path.is_file():
        try:
            cert = json.loads(path.read_text())
            if cert.get("key") != key or not cert.get("passed"):
                cert = None
        except (ValueError, OSError):
            cert = None
    if cert is None:
        if progress:
            print(f"certificate of {name} with {post} (whole box) ...", file=sys.stderr, flush=True)
        from lpvctrl.certify.certificate import certify, hold_certificate

        if opts.get("hold"):  # the controller is for a held u: so is its certificate
            if post.get("controller_rho", "common") != "common":
                raise ValueError(f"robot {r.name!r}: a hold certificate covers the plant-side mismatch only "
                                 f"(controller_rho 'common'), got {post['controller_rho']!r}")
            c = hold_certificate(plant, ctrl, float(opts["hold"]), mismatch=post.get("mismatch"))
        else:
            c = certify(plant, ctrl, synthesis_points_per_axis=2, gamma_claim=None, **cert_opts)
        if not c.passed:
            raise lpvctrl.CertificationError(f"physical controller of {r.name!r}: no certificate with {post}:\n"
                                             + c.summary(), None)
        cert = dict(c.to_dict(), key=key, options=cert_opts)
        lpvctrl.write_json_atomic(cert, path)
    info = dict(ctrl.info, certificate=cert, coverage=cert["coverage"],
                certificate_synthesis=ctrl.info.get("certificate"))
    return dataclasses.replace(ctrl, gamma=float(cert["gamma_certified"]), info=info), plant


#: words in a ``not_covered`` key that name the actuation: the hold of u, a servo, a lag, an actuator
_ACTUATION_WORDS = ("hold", "servo", "lag", "actuator")


def uncovered_actuation(not_covered: dict) -> list[str]:
    """The keys of a run's ``not_covered`` that are about the hold of u or an actuator (a
    certified run must list none: the demo exits 1 otherwise)."""
    return [k for k in (not_covered or {}) if any(w in k.lower() for w in _ACTUATION_WORDS)]


def run_label(robot, ctrl, plant) -> str:
    """"certified" for a controller of the robot's physical plant whose certificate passed (the
    envelope monitor then says whether the run stayed inside it), else "first round (not
    certified for the physics)"."""
    from .robots import get

    cert = (ctrl.info or {}).get("certificate") or {}
    phys = getattr(get(robot), "physical_plant", None)
    if phys and plant.name == phys and isinstance(cert, dict) and cert.get("passed") is True:
        return "certified"
    return "first round (not certified for the physics)"


def add_exchange_arguments(ap) -> None:
    """The exchange and stress flags shared by sim.closedloop and sim.render."""
    g = ap.add_argument_group("neighbour exchange (sim.exchange)")
    g.add_argument("--exchange-period", type=float, default=0.05, metavar="H",
                   help="send a round every H s (a multiple of the 10 ms control period; default 0.05); "
                        "0: the idealised continuous exchange of the first round")
    g.add_argument("--transport", type=float, default=None, metavar="S",
                   help="transport delay of a round, s (default: the plant's tau(rho_bar) at the send time)")
    g.add_argument("--packet-loss", type=float, default=0.0, metavar="P",
                   help="probability that a round is lost (for the whole network)")
    g.add_argument("--max-losses", type=int, default=None, metavar="K",
                   help="at most K rounds lost in a row (needed with --packet-loss)")
    g.add_argument("--jitter", type=float, default=0.0, metavar="J", help="extra delay U[0, J] s per round")
    g.add_argument("--exchange-seed", type=int, default=None, help="seed of the losses and jitter (default --seed)")
    s = ap.add_argument_group("stress (outside the certificate when large enough)")
    s.add_argument("--push", type=float, default=None, metavar="FORCE_N",
                   help="push force on the pushed agent, N (hand-point robots)")
    s.add_argument("--gust", type=float, default=None, metavar="SPEED",
                   help="vertical gust speed on the gusted agents, m/s (VTOL)")


def exchange_from_args(args, ap):
    """The exchange profile of the parsed flags (None: continuous) and the scenario keywords."""
    from .exchange import exchange_profile

    kw = {}
    if args.push is not None:
        kw["push_force"] = (0.0, float(args.push))
    if args.gust is not None:
        kw["gust_wind"] = (0.0, float(args.gust))
    if args.exchange_period == 0:
        if args.packet_loss or args.jitter or args.max_losses:
            ap.error("--packet-loss/--max-losses/--jitter: need a sampled exchange (--exchange-period > 0)")
        return None, kw
    if args.packet_loss and args.max_losses is None:
        ap.error(f"--max-losses: expected a bound on the losses in a row with --packet-loss {args.packet_loss}")
    prof = exchange_profile(args.exchange_period, args.transport, args.packet_loss, args.max_losses or 0,
                            args.jitter, args.seed if args.exchange_seed is None else args.exchange_seed)
    return prof, kw


def controller_from_args(robot, args):
    """--controller FILE, --published (the paper's gains), or the robot's physical controller."""
    from .robots import get

    if args.controller is not None or args.published or not getattr(get(robot), "physical_plant", None):
        return load_controller_for(robot, args.controller)
    return physical_controller(robot, progress=True)


def print_envelope(env: dict, label: str = "") -> None:
    cert = env.get("certificate", {})
    print(f"envelope{label}: inside = {env['inside']} ({env['fraction_inside']:.1%} of the periods); "
          f"certificate of plant {cert.get('plant')!r}, gamma {cert.get('gamma')}")
    for name, q in env["quantities"].items():
        flag = "ok " if q["inside"] else "OUT"
        extra = "" if q["inside"] else f"  (worst at t = {q['t_worst_violation']:.2f} s, by {q['worst_excess']:.3g})"
        rng_txt = f"[{q['min']:.4g}, {q['max']:.4g}]" if q["min"] is not None else f"max {q['max']:.4g}"
        print(f"  [{flag}] {name:28s} {rng_txt:24s} bound {q['bound']}{extra}")


@entry_point("sim.closedloop")
def main(argv=None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from .robots import names

    ap = argparse.ArgumentParser(prog="python -m sim.closedloop",
                                 description="Physics closed loop with the distributed controller")
    ap.add_argument("robot", choices=names(), help="a registered robot (e.g. unicycle)")
    ap.add_argument("--controller", default=None,
                    help="controller JSON (default: the robot's physical, certified controller)")
    ap.add_argument("--published", action="store_true", help="the paper's published gains (the figures' controller)")
    ap.add_argument("--agents", type=int, default=None, help="number of agents (default: the robot's)")
    ap.add_argument("--seconds", type=float, default=None, help="duration (default: the robot's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the consensus summary JSON here")
    ap.add_argument("--rerun", default=None, metavar="FILE.rrd", help="write a rerun recording of the run")
    add_exchange_arguments(ap)
    args = ap.parse_args(argv)
    if args.agents is not None and args.agents < 2:
        ap.error(f"--agents: expected at least 2 agents, got {args.agents}")
    if args.seconds is not None and not args.seconds > 0:
        ap.error(f"--seconds: expected a positive duration, got {args.seconds}")
    if args.controller and args.published:
        ap.error("--published: expected either --controller FILE or --published, got both")
    if args.out:
        check_output(args.out, ".json")
    if args.rerun:
        check_output(args.rerun, ".rrd", "--rerun")
    exchange, kw = exchange_from_args(args, ap)
    ctrl, plant = controller_from_args(args.robot, args)
    try:
        traj = run_scenario(args.robot, ctrl, args.agents, args.seconds, rng=args.seed, plant=plant, progress=True,
                            exchange=exchange, **kw)
    except TypeError as exc:  # a stress flag the robot's scenario does not take
        raise ValueError(f"{args.robot}: {exc}") from None
    summ = dict(summarize(traj), label=run_label(args.robot, ctrl, plant))
    keys = ("initial", "peak_after_disturbance", "t_peak", "final", "final_disagreement",
            "settling_time_5pct", "switches", "realtime_factor")
    print(f"{args.robot} x{traj.n_agents} [{summ['label']}]: " + ", ".join(f"{k} = {summ[k]:.4g}" for k in keys))
    print_envelope(summ["envelope"])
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
