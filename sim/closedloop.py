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
then the physics takes k steps of h (:class:`PhysicsLoop` runs steps 1-2 and the physics one control
period at a time, with the controllers outside it: :func:`simulate` drives it with the certified
controller, :mod:`sim.envs` with any policy). sigma(t) is an ``lpvctrl.signals.Switching`` (default: the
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
from lpvctrl.console import fmt  # noqa: E402

from ._cli import check_finite_args, check_output, check_physics_run, entry_point  # noqa: E402
from .metrics import consensus_error, disagreement  # noqa: E402
from .scenes import Scene  # noqa: E402

__all__ = [
    "control_substeps", "pattern_family", "default_switching", "SchedulingMonitor", "Trajectory",
    "Agents", "Signals", "Tick", "PhysicsLoop", "simulate", "run_scenario", "consensus_summary", "load_controller_for",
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


@dataclass
class Tick:
    """What the loop knows at one control tick, before the controllers act: s (index), t (s);
    sigma (topology index) and pattern P^sigma (N, N); x (N, n) the LPV state (for the metrics,
    not measured by the controllers); y (N, ny) the measured outputs; signals (:class:`Signals`);
    tau the transport delay tau(rho); received (N, dim) the messages of the round in use (the
    newest delivered one, one row per sender, the receiver's own row included) and age (the age
    of that round, held over the coming period, at its oldest); inside: whether this period is
    inside the certificate's envelope, violations (q,) bool (``EnvelopeMonitor.names``)."""

    s: int
    t: float
    sigma: int
    pattern: np.ndarray
    x: np.ndarray
    y: np.ndarray
    signals: Signals
    tau: float
    received: np.ndarray
    age: float
    inside: bool
    violations: np.ndarray


class PhysicsLoop:
    """The physics closed loop driven one control period at a time, with the controllers outside
    it (what :func:`simulate` runs with the certified controller, and what ``sim.envs`` runs with
    any policy). Per period: :meth:`sense` (messages to send this tick, (N, dim)) measures, runs
    the exchange and the envelope monitor and returns a :class:`Tick`; :meth:`act` (u (N, nu))
    records u and, unless the horizon is reached, actuates and advances the physics by one
    control period. :meth:`trajectory` is the :class:`Trajectory` so far.

    Arguments as :func:`simulate`'s; dim: the size of each agent's message (the controller
    state's, n, for the certified controller); nu: the size of u.
    """

    def __init__(self, agents: Agents, plant, seconds: float, dim: int, nu: int, control_dt: float = 0.01,
                 switch_period: float = 1.0, rng: np.random.Generator | int | None = 0,
                 patterns: np.ndarray | None = None, switching=None, exchange=None,
                 coverage: dict | None = None, controller=None):
        rng = np.random.default_rng(rng)
        self.agents, self.plant = agents, plant
        model = self.model = agents.model
        N = self.n = agents.n
        self.h = h = model.opt.timestep
        self.k = control_substeps(control_dt, h)
        if not seconds > 0:
            raise ValueError(f"seconds: expected a positive duration, got {seconds!r}")
        self.control_dt = float(control_dt)
        pats = pattern_family(plant, N) if patterns is None else np.asarray(patterns, dtype=float)
        if pats.ndim != 3 or pats.shape[1:] != (N, N):
            raise ValueError(f"patterns: expected shape (m, {N}, {N}), got {pats.shape}")
        if switching is None:
            switching = default_switching(pats.shape[0], seconds, switch_period, rng)
        switching.check_family(pats.shape[0])
        self.patterns = pats
        self.steps = steps = int(round(seconds / control_dt))
        self.data = mujoco.MjData(model)
        agents.reset(self.data, rng)
        from .envelope import EnvelopeMonitor, coverage_of
        from .exchange import ContinuousExchange, PhysicsExchange

        if coverage is None:
            if controller is None:
                raise ValueError("coverage: expected the certificate's coverage or the controller it comes from")
            coverage = coverage_of(controller, plant)
        if "actuators" not in coverage:  # what the plant says of the rig's actuators (the monitor checks the rig against it)
            lag = getattr(agents, "lag", None)
            coverage = dict(coverage, actuators=(f"first-order lag {lag:g} s in the plant" if lag is not None
                                                 else getattr(agents, "actuator_coverage", None) or "not modelled"))
        self.coverage = coverage
        # range-limited actuators: MuJoCo clamps ctrl to ctrlrange; a clamped input is not the controller's u
        lim = self._lim = np.flatnonzero(model.actuator_ctrllimited.astype(bool))
        self._c_lo, self._c_hi = model.actuator_ctrlrange[lim, 0], model.actuator_ctrlrange[lim, 1]
        self._c_scale = np.maximum(np.abs(self._c_lo), np.abs(self._c_hi))
        has_demand = lim.size > 0 or hasattr(agents, "demand")
        extra = {"actuator_demand": 1.0} if has_demand else {}
        if float(coverage.get("hold") or 0.0) > 0:  # a certificate for a hold covers control periods up to it
            extra["control_period"] = float(coverage["hold"])
        lag = getattr(agents, "lag", None)  # the actuator time constant the plant models: the rig's must not exceed it
        self._act_tc = float(agents.actuator_time_constant()) \
            if (lag is not None and hasattr(agents, "actuator_time_constant")) else None
        if self._act_tc is not None:
            extra["actuator_time_constant"] = float(lag)
        # a certificate covering a measured model error: the run must stay in the region it was measured over
        self._region = dict((coverage.get("model_error") or {}).get("region") or {})
        if self._region and not hasattr(agents, "region_values"):
            raise ValueError(f"coverage.model_error.region: the scenario {type(agents).__name__} cannot measure "
                             f"{sorted(self._region)} (no region_values)")
        extra.update({f"model_error_region[{k}]": float(b) for k, b in self._region.items()})
        self.monitor = EnvelopeMonitor(coverage, control_dt, extra=extra or None)
        self.demand = 0.0
        if exchange is None:
            self.link = ContinuousExchange(control_dt, N, dim, plant.delay.tau_bar)
        else:
            self.link = PhysicsExchange(exchange, control_dt, seconds, N, dim)
        T = steps + 1
        self.out_t = out_t = np.arange(T) * control_dt
        # a switch at a multiple of the control period takes effect at that tick (float-safe)
        self.sig_grid = np.asarray(switching.sigma(out_t + 1e-9 * control_dt), dtype=int).reshape(T)
        self.out_x = None  # (T, N, n), allocated at the first tick (n: the LPV state's size)
        self.out_u = np.zeros((T, N, nu))
        self.out_rho = np.zeros((T, N, plant.s))
        self.out_tau = np.zeros(T)
        self.out_age = np.zeros(T)
        self.out_rbar = np.zeros((T, plant.s))
        self.du_max = np.zeros(nu)
        self._u_prev = None
        self.out_q = np.zeros((T, model.nq))
        self.out_p = np.zeros((T, N, 3))
        self.s = 0  # the next tick to sense
        self._sensed = False
        self.wall_s = 0.0
        #: MuJoCo's warning texts, where the caller routes them here (mujoco.set_mju_user_warning)
        self.said: list[str] = []

    @property
    def done(self) -> bool:
        """True once the last tick (t = seconds) has been sensed."""
        return self.s > self.steps or (self.s == self.steps and self._sensed)

    def sense(self, messages) -> Tick:
        """Tick s: measure, send ``messages`` (N, dim) as this tick's round, receive, monitor."""
        if self._sensed or self.s > self.steps:
            raise RuntimeError("PhysicsLoop.sense: expected act() after the previous sense() "
                               f"(tick {self.s} of {self.steps})")
        s, data, agents = self.s, self.data, self.agents
        t = self.out_t[s]
        sigma = int(self.sig_grid[s])
        x, y = agents.measure(data, t)
        sig = agents.signals(data, t)
        tau = float(self.plant.delay.tau(sig.delay))
        xd, _ = self.link.step(t, messages, tau)
        age = self.link.last_age_sup  # the age of what is held until the next tick, at its oldest
        region = {}
        if self._region:
            got = agents.region_values(self.data, x)
            missing = sorted(set(self._region) - set(got))
            if missing:
                raise ValueError(f"coverage.model_error.region: the scenario does not measure {missing}")
            region = {f"model_error_region[{k}]": float(got[k]) for k in self._region}
        self.monitor.update(t, sig.plant, sig.controller, sig.common, age,
                            {"actuator_demand": self.demand, "control_period": self.control_dt,
                             "actuator_time_constant": self._act_tc or 0.0, **region})
        if self.out_x is None:
            self.out_x = np.zeros((self.steps + 1,) + np.shape(x))
        self.out_x[s], self.out_rho[s] = x, sig.plant
        self.out_tau[s], self.out_q[s], self.out_p[s] = tau, data.qpos, agents.positions(data)
        self.out_age[s], self.out_rbar[s] = age, sig.common
        self._sensed = True
        viol = self.monitor.last_violations()
        return Tick(s=s, t=float(t), sigma=sigma, pattern=self.patterns[sigma], x=x, y=y, signals=sig, tau=tau,
                    received=xd, age=age, inside=not bool(viol.any()), violations=viol)

    def act(self, u) -> None:
        """Apply u (N, nu) at the sensed tick and advance the physics by one control period (at
        the last tick, only record u)."""
        import time

        if not self._sensed:
            raise RuntimeError("PhysicsLoop.act: expected sense() first")
        w0 = time.perf_counter()
        s, data, agents, model = self.s, self.data, self.agents, self.model
        t = self.out_t[s]
        u = np.asarray(u, dtype=float)
        if self._u_prev is not None:
            self.du_max = np.maximum(self.du_max, np.max(np.abs(u - self._u_prev), axis=0))
        self._u_prev = u
        self.out_u[s] = u
        if not np.all(np.isfinite(u)):
            raise FloatingPointError(f"closed loop diverged at t = {t:.3f} s (non-finite input)")
        self._sensed = False
        if s == self.steps:
            self.s += 1
            return
        agents.actuate(data, t, u)
        lim = self._lim
        if lim.size:  # how far past its range each limited actuator is driven (1 = at the limit)
            c = data.ctrl[lim]
            c_lo, c_hi, c_scale = self._c_lo, self._c_hi, self._c_scale
            self.demand = float(np.max(np.where(c >= 0, c / np.where(c_hi > 0, c_hi, c_scale),
                                                c / np.where(c_lo < 0, c_lo, -c_scale))))
        if hasattr(agents, "demand"):  # the scenario's own input limits (e.g. a yaw-rate limit)
            self.demand = max(self.demand, float(agents.demand()))
        h = self.h
        for j in range(self.k):
            agents.physics_substep(data, t + j * h)
            mujoco.mj_step(model, data)
        if data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:  # the physics blew up: stop now
            raise FloatingPointError(f"closed loop diverged at t = {t:.3f} s (MuJoCo: bad acceleration, "
                                     f"{self.said[-1] if self.said else 'mjWARN_BADQACC'})")
        agents.after_control(data, t + self.control_dt, self.control_dt)
        self.s += 1
        self.wall_s += time.perf_counter() - w0

    def warnings(self) -> dict:
        """MuJoCo's warnings so far: {name: count} (empty when the physics stayed sane)."""
        data = self.data
        return {mujoco.mjtWarning(i).name: int(data.warning[i].number)
                for i in range(len(data.warning)) if data.warning[i].number}

    def trajectory(self) -> Trajectory:
        """The :class:`Trajectory` of the ticks sensed so far."""
        T = self.s + (1 if self._sensed else 0)
        if T == 0:
            raise RuntimeError("PhysicsLoop.trajectory: no tick sensed yet")
        agents, control_dt = self.agents, self.control_dt
        sig_grid = self.sig_grid[:T]
        out_t = self.out_t[:T]
        mon = agents.monitor.report() if agents.monitor is not None else {}
        idx = np.concatenate([[0], np.flatnonzero(np.diff(sig_grid)) + 1])
        applied = lpvctrl.signals.explicit_switching(out_t[idx], sig_grid[idx], self.patterns.shape[0])
        ser = self.monitor.series()
        env = self.monitor.report()
        umax = np.max(np.abs(self.out_u[:T]), axis=(0, 1))
        hold_cov = float(self.coverage.get("hold") or 0.0)
        hold_info = {"hold_s": float(control_dt), "certified_hold_s": hold_cov,
                     "largest_jump_of_u_between_ticks": self.du_max.tolist(), "largest_abs_u": umax.tolist()}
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
        _cover_model_error(self.coverage, env, uncovered, getattr(agents, "model_error_keys", ()))
        return Trajectory(robot=agents.robot, t=out_t, x=self.out_x[:T], u=self.out_u[:T], rho=self.out_rho[:T],
                          sigma=sig_grid, tau=self.out_tau[:T], qpos=self.out_q[:T], positions=self.out_p[:T],
                          patterns=self.patterns, control_dt=control_dt, physics_dt=self.h, wall_s=self.wall_s,
                          monitor=mon, events=agents.events(), switching=applied, envelope=env,
                          envelope_series={k: ser[k] for k in ("inside", "violations", "names")},
                          rho_bar=self.out_rbar[:T], age=self.out_age[:T], exchange=self.link.as_dict(),
                          not_covered=uncovered)


def _cover_model_error(coverage: dict, env: dict, uncovered: dict, keys) -> None:
    """With a certificate that covers a measured model error (``coverage["model_error"]``) and a run
    that stayed inside the region it was measured over, the run's model-error entries (``keys``)
    move from ``uncovered`` to ``env["covered"]["model_error"]``; the measured residual (the part
    the channel does not cover) is listed as ``model_error_residual`` when it is not 0. Outside
    the region (or without one) nothing moves: the measured size says nothing there."""
    me = coverage.get("model_error")
    if not me:
        return
    names = [f"model_error_region[{k}]" for k in (me.get("region") or {})]
    q = env.get("quantities") or {}
    inside = bool(names) and all(q.get(n, {}).get("inside", False) for n in names)
    rec = {"size": me.get("size"), "on": me.get("on"), "rows": me.get("rows"), "how": me.get("how"),
           "region": me.get("region"), "run_inside_region": inside}
    if inside:
        rec["measured_in_run"] = {k: uncovered.pop(k) for k in list(keys) if k in uncovered}
        env["covered"] = dict(env.get("covered") or {}, model_error=rec)
    else:
        env["model_error"] = rec
    if float(me.get("residual") or 0.0) > 0:
        uncovered["model_error_residual"] = {
            "what": "the part of the rigid body's measured one-period departure from the LPV model that is not "
                    "proportional to the state and input (measured at x = 0, u = 0 over the hidden states of the "
                    "region): an additive residual, not covered by the model-error channel",
            "largest_rate_error": float(me["residual"]), "how": me.get("how")}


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

    The loop is :class:`PhysicsLoop`; the controllers (one per agent, vectorised here) send
    their states x_k,i as the messages.
    """
    import time

    controller.check_plant(plant)  # by content (dimensions, parameters): a plant's name is a label
    loop = PhysicsLoop(agents, plant, seconds, controller.n, controller.nu, control_dt=control_dt,
                       switch_period=switch_period, rng=rng, patterns=patterns, switching=switching,
                       exchange=exchange, coverage=coverage, controller=controller)
    xk = np.zeros((agents.n, controller.n))
    bar = None
    if progress:
        from lpvctrl.console import progress_bar
        bar = progress_bar(progress, loop.steps, f"physics {agents.robot} x{agents.n}", "tick", leave=False)
    wall0 = time.perf_counter()
    prev_warning = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(loop.said.append)  # warnings come here, not into a stray MUJOCO_LOG.TXT
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging loop: one line below, no numpy noise
            for s in range(loop.steps + 1):
                tick = loop.sense(xk)
                nb = tick.pattern @ tick.received
                g = controller.at_many(tick.signals.controller)
                u = (np.einsum("nij,nj->ni", g["Ca"], xk) + np.einsum("nij,nj->ni", g["Cb"], nb)
                     + np.einsum("nij,nj->ni", g["Da"], tick.y))
                if s < loop.steps:
                    f = np.einsum("nij,nj->ni", g["Mb"], nb) + np.einsum("nij,nj->ni", g["Ba"], tick.y)
                    xk_next = _rk4_linear(g["Ma"], xk, f, control_dt)
                loop.act(u)
                if s < loop.steps:
                    xk = xk_next
                if bar is not None and s < loop.steps:
                    bar.update(1)
    finally:
        mujoco.set_mju_user_warning(prev_warning)
    if bar is not None:
        bar.close()
    loop.wall_s = time.perf_counter() - wall0
    warn = loop.warnings()
    if warn:  # the physics is not to be trusted (one line and exit 2 at the entry points)
        raise FloatingPointError(f"MuJoCo warnings during the closed loop: {warn}"
                                 + (f" ({loop.said[-1]})" if loop.said else ""))
    return loop.trajectory()


_SIM_KEYS = ("control_dt", "switch_period", "progress", "patterns", "switching", "exchange", "coverage")


def run_scenario(robot, controller, n_agents: int | None = None, seconds: float | None = None,
                 rng=0, plant=None, **kw) -> Trajectory:
    """Robot ``robot``'s scenario (``Robot.scenario``) with N agents for ``seconds`` (defaults:
    the robot's). Keywords of :func:`simulate` go there, the rest to the scenario. With the
    robot's physical plant (by content: :meth:`sim.robots.Robot.plant_role`) and no ``exchange``
    given, the exchange is :func:`sim.exchange.default_exchange` (the one its certificate's tau_bar
    is sized for), and without ``switch_period`` the plant file's ``[schedule] switch_period``."""
    from .robots import get

    r = get(robot)
    check_physics_run(n_agents, seconds)
    plant = lpvctrl.load_plant(r.plant) if plant is None else plant
    sim_kw = {k: kw.pop(k) for k in _SIM_KEYS if k in kw}
    physical = r.plant_role(plant) == "physical"
    if "switch_period" not in sim_kw and physical and plant.schedule is not None:
        sim_kw["switch_period"] = plant.schedule.switch_period  # the plant file's [schedule]
    if "exchange" not in sim_kw and physical:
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
    entry = {"what": "the rigid body's departure from the LPV model it is certified on (linearisation and "
                     "trajectory errors against MuJoCo, by input amplitude): measured by the fidelity report, not covered",
             "fidelity_report": str(path), "command": f"python -m sim.fidelity {traj.robot}", "report": rep}
    covered_me = ((summ.get("envelope") or {}).get("covered") or {}).get("model_error")
    if covered_me and covered_me.get("run_inside_region"):
        # the certificate's model-error channel covers it, with the size sim.fidelity measured over the region
        covered_me.setdefault("measured_in_run", {})["state_outside_the_lpv_model"] = dict(
            entry, what="the rigid body's departure from the LPV model: covered by the certificate's model-error "
                        f"channel (size {covered_me.get('size')}, {covered_me.get('how')}); the run stayed inside the "
                        "region it was measured over")
        return summ
    summ["not_covered"] = dict(summ.get("not_covered") or {}, state_outside_the_lpv_model=entry)
    return summ


def load_controller_for(robot, path: str | Path | None):
    """(controller, plant): the controller from ``path`` (or the published gains of the robot's
    paper plant when None) and the plant it runs on, checked by content, not by name: the plant
    the controller carries (or, for a file without plant data, the robot's plant it fits) must
    have the robot's LPV interface (:meth:`sim.robots.Robot.plant_role`), and the controller's
    certificate must cover what the robot's run needs (:meth:`sim.robots.Robot.check_controller`).
    A controller that does not fit is a one-line ValueError naming the field."""
    from .robots import get

    r = get(robot)
    if path is None:
        plant = lpvctrl.load_plant(r.plant)
        return lpvctrl.published_for(plant), plant
    ctrl = lpvctrl.load_controller(path)
    if ctrl.plant_data is not None:
        plant = ctrl.embedded_plant()
    else:  # files written before plant data was embedded: the robot's plant it fits, physical first
        fits = []
        for ref in reversed(list(r.plants().values())):
            try:
                ctrl.check_plant(ref)
                fits.append(ref)
            except ValueError:
                pass
        if not fits:
            ctrl.check_plant(r.plants()["paper"])  # raises, naming the dimensions
        plant = fits[0]
    try:
        ctrl.check_plant(plant)
        r.check_controller(ctrl, plant)
    except ValueError as exc:
        raise ValueError(f"controller file {path}: {exc}") from None
    return ctrl, plant


def physical_controller(robot, cache_dir=None, progress: bool = False):
    """(controller, plant) of the robot's physical plant (``Robot.physical_plant``), synthesised
    and certified through the one cache (``lpvctrl.cached_synthesis``, default renders/cache)
    with the options of that plant file's ``[design]`` table (``plant.design``).

    Options the synthesis does not take (``mismatch``, ``controller_rho``: MATH §9.3; a
    ``model_error``, with the hold: :func:`lpvctrl.certify.hold_certificate`) are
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
    name = r.physical_plant
    if not name:
        raise ValueError(f"robot {r.name!r}: no physical plant (Robot.physical_plant); pass --controller")
    plant = lpvctrl.load_plant(name)
    design = plant.design  # the plant file's [design] table: the one place these options live
    opts = {"mode": "vertex", **design.synthesis_options()}
    post = design.certificate_options()
    known = inspect.signature(lpvctrl.synthesize).parameters
    ctrl, _, _ = lpvctrl.cached_synthesis(name, cache_dir, progress=progress, **opts)
    if not post or not (any(np.atleast_1d(post.get("mismatch", [0.0]))) or post.get("model_error")):
        return ctrl, plant
    from lpvctrl.synth.cache import default_cache_dir

    cert_opts = {"delay_rate": opts.get("delay_rate", "grad"), "region": "box", **post}
    if opts.get("hold"):
        cert_opts["hold"] = float(opts["hold"])  # part of the key: a certificate for another hold is not this one
    key = hashlib.sha256(json.dumps([ctrl.info.get("cache_key"), cert_opts], sort_keys=True,
                                    default=str).encode()).hexdigest()[:12]
    path = Path(default_cache_dir() if cache_dir is None else cache_dir) / f"{name}-cert-{key}.json"
    cert = None
    if path.is_file():
        try:
            cert = json.loads(path.read_text())
            if cert.get("key") != key or not cert.get("passed") or cert.get("sha256") != _cert_sha256(cert):
                cert = None  # another key, not passed, or edited after it was written: certify again
        except (ValueError, OSError, AttributeError):
            cert = None
    if cert is None:
        if progress:
            print(f"certificate of {name} with {post} (whole box) ...", file=sys.stderr, flush=True)
        from lpvctrl.certify.certificate import certify, hold_certificate

        if opts.get("hold"):  # the controller is for a held u: so is its certificate
            if post.get("controller_rho", "common") != "common":
                raise ValueError(f"robot {r.name!r}: a hold certificate covers the plant-side mismatch only "
                                 f"(controller_rho 'common'), got {post['controller_rho']!r}")
            c = hold_certificate(plant, ctrl, float(opts["hold"]), mismatch=post.get("mismatch"),
                                 model_error=post.get("model_error"))
        else:
            c = certify(plant, ctrl, synthesis_points_per_axis=2, gamma_claim=None, **cert_opts)
        if not c.passed:
            raise lpvctrl.CertificationError(f"physical controller of {r.name!r}: no certificate with {post}:\n"
                                             + c.summary(), None)
        cert = dict(c.to_dict(), key=key, options=cert_opts)
        cert["sha256"] = _cert_sha256(cert)
        lpvctrl.write_json_atomic(cert, path)
        note = "certified in this run"
    else:
        note = f"recorded, not re-checked (certificate cache {path.name}; its hash matches)"
    info = dict(ctrl.info, certificate=cert, coverage=cert["coverage"],
                certificate_synthesis=ctrl.info.get("certificate"))
    return dataclasses.replace(ctrl, gamma=float(cert["gamma_certified"]), info=info)._set_record(note), plant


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
    r = get(robot)
    phys = getattr(r, "physical_plant", None)
    if phys and plant.name == phys and isinstance(cert, dict) and cert.get("passed") is True:
        return "certified" if getattr(r, "actuators_modelled", True) else CERTIFIED_EXCEPT_ACTUATORS
    return "first round (not certified for the physics)"


#: the label of a certified run on a robot whose actuators neither its plant nor its rig models
CERTIFIED_EXCEPT_ACTUATORS = "certified except its actuators (not modelled)"


def _cert_sha256(cert: dict) -> str:
    """sha256 of a cached physical certificate (everything but its own ``sha256``)."""
    import hashlib
    import json

    text = json.dumps({k: v for k, v in cert.items() if k != "sha256"}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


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


#: the largest magnitudes of the stress options (a 1e308 N push is finite but breaks the physics)
STRESS_LIMITS = {"push": 1e6, "gust": 1e3}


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
          f"certificate of plant {cert.get('plant')!r}, gamma {fmt(cert.get('gamma'))} "
          f"({cert.get('checked', 'not recorded')})")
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
    # finite values at the door (--push nan ran into a MuJoCo-warning traceback and a stray
    # MUJOCO_LOG.TXT), and a run size the scene and the recorder can hold
    check_finite_args(args, STRESS_LIMITS)
    check_physics_run(args.agents, args.seconds)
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
