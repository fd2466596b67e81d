"""The physics loop of the engine floor: MuJoCo + per-agent distributed controller + delayed
neighbour exchange, for any population of agents (:class:`Agents`); it names no robot.

Every control period T_c = k h (k an integer, checked) each agent i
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

Every run is watched by the envelope monitor (:mod:`sim.envelope`): per control period, each
agent's rho_i, its rate, the mismatch against the formation's common rho_bar, and the age of the
neighbour sample in use, against what the controller's certificate covers. The
:class:`Trajectory` carries the robot (the ``Robot`` of the scene the agents live in) and its
compiled scene, ``envelope`` (the summary) and ``envelope_series`` (per period: ``inside`` (T,)
bool, ``violations`` (T, q) bool, ``names`` (q,)), and ``not_covered``: the parts of the run no
certificate covers yet, each with its size.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

import lpvctrl

from .metrics import consensus_error, disagreement
from .scenes import Scene

__all__ = [
    "control_substeps", "pattern_family", "default_switching", "SchedulingMonitor", "Trajectory",
    "Agents", "Signals", "Tick", "PhysicsLoop", "simulate", "consensus_summary",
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

    robot: object  # the sim.robots.Robot that ran (its scene's); the floor does not import the registry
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
    #: CPU seconds of this process in the loop (what a loaded machine does not inflate; 0: not measured)
    cpu_s: float = 0.0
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
    #: the compiled scene the run is on (``scene.model``: what a video or a recording draws)
    scene: Scene | None = None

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

    n: N; scene, model: the assembled scene (``scene.robot`` is the robot: the run's
    :class:`Trajectory` carries it); nu, ny: sizes; monitor: a :class:`SchedulingMonitor` or
    None (kept for old scenarios; the loop's own envelope monitor needs :meth:`signals`);
    lag: the first-order actuator lag (s) the plant models, or None (then the envelope also
    watches the rig's :meth:`actuator_time_constant` against it, where the scenario has one);
    actuator_coverage: what the certificate's coverage says of the actuators when the plant
    models no lag (None: "not modelled").
    """

    n: int
    scene: Scene
    model: mujoco.MjModel
    nu: int
    ny: int
    monitor = None
    lag: float | None = None
    actuator_coverage: str | None = None

    def reset(self, data: mujoco.MjData, rng: np.random.Generator) -> None: ...
    def measure(self, data, t) -> tuple[np.ndarray, np.ndarray]: ...  # x (N, n), y (N, ny)
    def scheduling(self, data, t) -> tuple[np.ndarray, np.ndarray]: ...  # rho_i (N, s), rho_delay (s,)
    def actuate(self, data, t, u) -> None: ...
    def physics_substep(self, data, t) -> None: ...
    # optional: substep_runs(t, h, k) -> run lengths (summing to k) over which physics_substep
    # changes nothing, so that the loop steps MuJoCo once per run (mj_step with nstep); or None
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


def _apply(G, z):
    """Each agent's gain times its vector: G (N, p, q) per agent, or (p, q) shared by all; z (N, q)."""
    return z @ G.T if G.ndim == 2 else np.einsum("nij,nj->ni", G, z)


def _rk4_linear(Ma, x, f, h):
    """RK4 of x' = Ma x + f over h with f held; Ma (N, n, n) per agent or (n, n) shared, x, f (N, n)."""
    def rhs(z):
        return _apply(Ma, z) + f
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
            lag = agents.lag
            coverage = dict(coverage, actuators=(f"first-order lag {lag:g} s in the plant" if lag is not None
                                                 else agents.actuator_coverage or "not modelled"))
        self.coverage = coverage
        # range-limited actuators: MuJoCo clamps ctrl to ctrlrange; a clamped input is not the controller's u
        lim = self._lim = np.flatnonzero(model.actuator_ctrllimited.astype(bool))
        # all actuators limited (the usual case): read ctrl as one view, not a fancy index, every tick
        self._lim_read = slice(0, lim.size) if np.array_equal(lim, np.arange(lim.size)) else lim
        self._c_lo, self._c_hi = model.actuator_ctrlrange[lim, 0], model.actuator_ctrlrange[lim, 1]
        self._c_scale = np.maximum(np.abs(self._c_lo), np.abs(self._c_hi))
        # the divisors of the demand (fixed for the run): a side without a range uses the other's scale
        self._c_den_hi = np.where(self._c_hi > 0, self._c_hi, self._c_scale)
        self._c_den_lo = np.where(self._c_lo < 0, self._c_lo, -self._c_scale)
        has_demand = lim.size > 0 or hasattr(agents, "demand")
        extra = {"actuator_demand": 1.0} if has_demand else {}
        if float(coverage.get("hold") or 0.0) > 0:  # a certificate for a hold covers control periods up to it
            extra["control_period"] = float(coverage["hold"])
        lag = agents.lag  # the actuator time constant the plant models: the rig's must not exceed it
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
        self.cpu_s = 0.0  # this process's CPU time in the loop (simulate sets both)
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
            self.du_max = np.maximum(self.du_max, np.abs(u - self._u_prev).max(axis=0))
        self._u_prev = u
        self.out_u[s] = u
        if not np.isfinite(u).all():
            raise FloatingPointError(f"closed loop diverged at t = {t:.3f} s (non-finite input)")
        self._sensed = False
        if s == self.steps:
            self.s += 1
            return
        agents.actuate(data, t, u)
        lim = self._lim
        if lim.size:  # how far past its range each limited actuator is driven (1 = at the limit)
            c = data.ctrl[self._lim_read]
            self.demand = float(np.where(c >= 0, c / self._c_den_hi, c / self._c_den_lo).max())
        if hasattr(agents, "demand"):  # the scenario's own input limits (e.g. a yaw-rate limit)
            self.demand = max(self.demand, float(agents.demand()))
        h = self.h
        # a scenario whose physics_substep is the same over runs of substeps says so (substep_runs:
        # the lengths of those runs, summing to k); each run is then one mj_step(nstep=n) call, the
        # same steps as one call per substep
        runs = agents.substep_runs(t, h, self.k) if hasattr(agents, "substep_runs") else None
        if runs is None:
            for j in range(self.k):
                agents.physics_substep(data, t + j * h)
                mujoco.mj_step(model, data)
        else:
            j = 0
            for n in runs:
                agents.physics_substep(data, t + j * h)
                mujoco.mj_step(model, data, nstep=n)
                j += n
            if j != self.k:
                raise RuntimeError(f"substep_runs: expected runs summing to {self.k} substeps, got {list(runs)}")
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
        return Trajectory(robot=agents.scene.robot, scene=agents.scene, t=out_t, x=self.out_x[:T], u=self.out_u[:T], rho=self.out_rho[:T],
                          sigma=sig_grid, tau=self.out_tau[:T], qpos=self.out_q[:T], positions=self.out_p[:T],
                          patterns=self.patterns, control_dt=control_dt, physics_dt=self.h, wall_s=self.wall_s, cpu_s=self.cpu_s,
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


#: from this many agents on, :func:`simulate` forms the neighbour sums with sparse patterns
SPARSE_PATTERNS_FROM = 64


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
    # large rings: the neighbour sum through the sparse pattern (2 sigma + 1 entries a row), not a
    # dense (N, N) product
    sparse = None
    if agents.n >= SPARSE_PATTERNS_FROM:
        import scipy.sparse

        sparse = [scipy.sparse.csr_array(P) for P in loop.patterns]
    g, rho_g = None, None  # the gains, re-evaluated only when a controller's schedule moves
    bar = None
    if progress:
        from lpvctrl.console import progress_bar
        bar = progress_bar(progress, loop.steps, f"physics {agents.scene.robot.name} x{agents.n}", "tick", leave=False)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    prev_warning = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(loop.said.append)  # warnings come here, not into a stray MUJOCO_LOG.TXT
    try:
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging loop: one line below, no numpy noise
            for s in range(loop.steps + 1):
                tick = loop.sense(xk)
                nb = tick.pattern @ tick.received if sparse is None else sparse[tick.sigma] @ tick.received
                rho_c = tick.signals.controller
                if g is None or not np.array_equal(rho_c, rho_g):
                    rho_g = np.array(rho_c, dtype=float, copy=True)
                    if np.all(rho_g == rho_g[:1]):  # every controller on one rho: one set of gains for all
                        g = {k: v[0] for k, v in controller.at_many(rho_g[:1]).items()}
                    else:
                        g = controller.at_many(rho_g)
                u = _apply(g["Ca"], xk) + _apply(g["Cb"], nb) + _apply(g["Da"], tick.y)
                if s < loop.steps:
                    f = _apply(g["Mb"], nb) + _apply(g["Ba"], tick.y)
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
    loop.cpu_s = time.process_time() - cpu0
    warn = loop.warnings()
    if warn:  # the physics is not to be trusted (one line and exit 2 at the entry points)
        raise FloatingPointError(f"MuJoCo warnings during the closed loop: {warn}"
                                 + (f" ({loop.said[-1]})" if loop.said else ""))
    return loop.trajectory()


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
        "robot": traj.robot.name, "n_agents": traj.n_agents, "seconds": float(traj.t[-1]),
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
