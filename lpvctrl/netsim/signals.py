"""Exogenous signals of the networked closed loop: scheduling rho(t), switching sigma(t), disturbances w(t).

* :class:`Schedule` — rho(t): (s,) and its derivative, with the paper's signals
  (:func:`paper_unicycle`: rho1 = 5 sin t, rho2 = |cos 5t|; :func:`paper_vtol`: rho = sin^2(0.01 t))
  or any user function with its derivative (:func:`schedule_from_functions`); a plant file's
  ``[schedule]`` (or ``--schedule``) as data: :func:`schedule_from_spec`, :func:`plant_schedule`.
* :class:`Switching` — sigma(t) in {0, ..., m-1} (0-based index into the pattern family), piecewise
  constant, right-continuous: sigma(t) = modes[k] for times[k] <= t < times[k+1]. Built as the
  paper's (46) / (52) (:func:`paper_switching`: a uniform draw phi ~ U(0, 1) every ``period``
  seconds, compared with thresholds), with a minimum dwell time (:func:`dwell_switching`), or
  from an explicit schedule (:func:`explicit_switching`).
* :class:`Disturbance` — w(t): (N, nw), a sum of terms g(t) * mask, mask (N, nw) selecting the
  chosen agents and channels: :func:`step`, :func:`pulse` (the paper's 0.5 (H(t) - H(t - 5))),
  :func:`disturbance_function` (any scalar profile), or a user function returning (N, nw).

* Delay profiles tau(t) for ``simulate(delay=)``: :class:`PlantDelay` (the plant's
  tau(rho_bar(t)), the default), :class:`ConstantDelay`, :class:`FunctionDelay` (any tau(t)
  with a declared bound, for falsifiers) and :class:`SampledExchange` (sample-and-hold
  exchange with transport delay, whole-network packet loss with at most K losses in a row, and
  jitter; certified bound :attr:`SampledExchange.tau_bar_eff`, MATH §9.1).
* Per-agent scheduling offsets delta_i(t) (MATH §9.3): :class:`RhoOffsets` (piecewise
  constant) and :func:`random_offsets` (seeded, uniform in [-D, D]).

Random constructors take ``rng: numpy.random.Generator | int | None``; the same seed gives the
same signal.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Schedule", "paper_unicycle", "paper_vtol", "schedule_from_functions", "constant_schedule",
    "schedule_from_spec", "plant_schedule", "parse_schedule_option",
    "Switching", "paper_switching", "dwell_switching", "explicit_switching", "constant_switching",
    "PAPER_THRESHOLDS",
    "Disturbance", "step", "pulse", "disturbance_function", "no_disturbance", "parse_disturbance",
]


# ============================================================================ scheduling
@dataclass(frozen=True)
class Schedule:
    """Scheduling signal rho(t): (s,) with derivative drho(t): (s,).

    ``fn(t)`` and ``dfn(t)`` accept a scalar t and return (s,) (they may also accept an array
    t: (T,) and return (T, s); :meth:`sample` uses that when it works). names: (s,) labels.
    """

    fn: Callable
    dfn: Callable
    names: tuple[str, ...]
    description: str = ""

    @property
    def s(self) -> int:
        return len(self.names)

    def rho(self, t: float) -> np.ndarray:
        """rho(t): (s,)."""
        return np.asarray(self.fn(float(t)), dtype=float).reshape(self.s)

    def drho(self, t: float) -> np.ndarray:
        """d rho / dt at t: (s,)."""
        return np.asarray(self.dfn(float(t)), dtype=float).reshape(self.s)

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """rho and drho on times t: (T,) -> ((T, s), (T, s))."""
        t = np.asarray(t, dtype=float).reshape(-1)
        try:
            r = np.asarray(self.fn(t), dtype=float).reshape(t.size, self.s)
            d = np.asarray(self.dfn(t), dtype=float).reshape(t.size, self.s)
        except (TypeError, ValueError):
            r = np.array([self.rho(ti) for ti in t]).reshape(t.size, self.s)
            d = np.array([self.drho(ti) for ti in t]).reshape(t.size, self.s)
        return r, d

    def check(self, box, t) -> None:
        """Raise ValueError if rho or drho leaves ``box`` (lower/upper/rate, names) on times t: (T,)."""
        if len(box.names) != self.s:
            raise ValueError(f"schedule: expected {len(box.names)} parameters {list(box.names)}, "
                             f"given {self.s} {list(self.names)}")
        r, d = self.sample(t)
        tol = 1e-9
        for j in range(self.s):
            lo, hi = float(box.lower[j]), float(box.upper[j])
            if r[:, j].min() < lo - tol or r[:, j].max() > hi + tol:
                k = int(np.argmax((r[:, j] < lo - tol) | (r[:, j] > hi + tol)))
                raise ValueError(f"schedule: parameter {box.names[j]!r} leaves the box: expected "
                                 f"[{lo}, {hi}], given {r[k, j]:.6g} at t = {t[k]:.6g}")
            v = float(box.rate[j])
            if np.abs(d[:, j]).max() > v * (1 + 1e-9) + tol:
                k = int(np.argmax(np.abs(d[:, j])))
                raise ValueError(f"schedule: rate of {box.names[j]!r} exceeds its bound: expected "
                                 f"|d/dt| <= {v}, given {d[k, j]:.6g} at t = {t[k]:.6g}")


def _u_fn(t):
    t = np.asarray(t, dtype=float)
    return np.stack([5.0 * np.sin(t), np.abs(np.cos(5.0 * t))], axis=-1)


def _u_dfn(t):
    t = np.asarray(t, dtype=float)
    # d|cos 5t|/dt = -5 sin 5t sign(cos 5t) (one-sided at the zeros of cos 5t; sign(0) = 0)
    return np.stack([5.0 * np.cos(t), -5.0 * np.sin(5.0 * t) * np.sign(np.cos(5.0 * t))], axis=-1)


def paper_unicycle() -> Schedule:
    """Example 1: rho1 = 5 sin t (yaw rate, rad/s), rho2 = |cos 5t| (delay schedule)."""
    return Schedule(_u_fn, _u_dfn, ("rho1", "rho2"), "rho1 = 5 sin t, rho2 = |cos 5t|")


def _v_fn(t):
    return np.asarray(np.sin(0.01 * np.asarray(t, dtype=float)) ** 2)[..., None]


def _v_dfn(t):
    return np.asarray(0.01 * np.sin(0.02 * np.asarray(t, dtype=float)))[..., None]


def paper_vtol() -> Schedule:
    """Example 2: rho = sin^2(0.01 t) (airspeed parameter)."""
    return Schedule(_v_fn, _v_dfn, ("rho",), "rho = sin^2(0.01 t)")


_SHAPES = {  # shape -> (f(x), f'(x))
    "sin": (np.sin, np.cos),
    "cos": (np.cos, lambda x: -np.sin(x)),
    # one-sided at the zeros (sign(0) = 0), as the paper's |cos 5t|
    "abs_sin": (lambda x: np.abs(np.sin(x)), lambda x: np.cos(x) * np.sign(np.sin(x))),
    "abs_cos": (lambda x: np.abs(np.cos(x)), lambda x: -np.sin(x) * np.sign(np.cos(x))),
    "sin2": (lambda x: np.sin(x) ** 2, lambda x: np.sin(2.0 * x)),
}


def _piecewise_linear(t_k: np.ndarray, v_k: np.ndarray):
    """rho(t) linear between the knots (t_k (K,), v_k (K, s)), held outside; its (one-sided) slope."""
    slopes = np.diff(v_k, axis=0) / np.diff(t_k)[:, None]

    def fn(t):
        t = np.asarray(t, dtype=float)
        return np.stack([np.interp(t, t_k, v_k[:, j]) for j in range(v_k.shape[1])], axis=-1)

    def dfn(t):
        t = np.asarray(t, dtype=float)
        k = np.searchsorted(t_k, t, side="right") - 1
        inside = (k >= 0) & (k < t_k.size - 1)
        out = slopes[np.clip(k, 0, t_k.size - 2)]
        return np.where(inside[..., None], out, 0.0)

    return fn, dfn


def schedule_from_spec(spec, box) -> Schedule:
    """The :class:`Schedule` a :class:`lpvctrl.model.plantopts.ScheduleSpec` describes (a plant
    file's ``[schedule]``, a ``--schedule`` option), for the parameters of ``box``."""
    names = tuple(box.names)
    p = dict(spec.params)
    if spec.kind == "constant":
        return dataclasses.replace(constant_schedule(p["value"], names), description=spec.description)
    if spec.kind == "sine":
        off, amp, om, ph = (np.asarray(p[k], dtype=float) for k in ("offset", "amplitude", "omega", "phase"))
        shp = p["shape"]

        def fn(t):
            t = np.asarray(t, dtype=float)[..., None]
            x = om * t + ph
            return off + amp * np.stack([_SHAPES[sh][0](x[..., j]) for j, sh in enumerate(shp)], axis=-1)

        def dfn(t):
            t = np.asarray(t, dtype=float)[..., None]
            x = om * t + ph
            return amp * om * np.stack([_SHAPES[sh][1](x[..., j]) for j, sh in enumerate(shp)], axis=-1)

        return Schedule(fn, dfn, names, spec.description)
    if spec.kind == "ramp":
        a, b = np.asarray(p["start"], float), np.asarray(p["end"], float)
        fn, dfn = _piecewise_linear(np.array([0.0, float(p["duration"])]), np.stack([a, b]))
        return Schedule(fn, dfn, names, spec.description)
    if spec.kind == "random":
        per, hz = float(p["period"]), float(p["horizon"])
        K = int(math.ceil(hz / per)) + 1
        rng = np.random.default_rng(int(p["seed"]))
        lo, hi = box.lower, box.upper
        step = np.where(np.isfinite(box.rate), box.rate * float(p["rate_fraction"]) * per, np.inf)
        v = np.empty((K, box.s))
        v[0] = rng.uniform(lo, hi)
        for k in range(1, K):  # each knot reachable from the last at the rate bound, inside the box
            v[k] = rng.uniform(np.maximum(lo, v[k - 1] - step), np.minimum(hi, v[k - 1] + step))
        fn, dfn = _piecewise_linear(per * np.arange(K), v)
        return Schedule(fn, dfn, names, spec.description)
    if spec.kind == "samples":
        fn, dfn = _piecewise_linear(np.asarray(p["t"], float), np.asarray(p["values"], float))
        return Schedule(fn, dfn, names, spec.description)
    raise ValueError(f"schedule.kind: expected constant, sine, ramp, random or samples, got {spec.kind!r}")


def plant_schedule(plant) -> Schedule:
    """The plant's default scheduling signal: its file's ``[schedule]``, or the documented default
    of its box (:func:`lpvctrl.model.plantopts.default_schedule_spec`)."""
    from lpvctrl.model.plantopts import schedule_spec_for

    return schedule_from_spec(schedule_spec_for(plant), plant.box)


def parse_schedule_option(text: str, plant, option: str = "--schedule"):
    """A ``--schedule`` value as a :class:`lpvctrl.model.plantopts.ScheduleSpec`: a kind name
    (``constant``: the box centre; ``sine``: the default sweep; ``ramp``: lower to upper at the
    rate bounds; ``random``: seed 0), ``plant`` (the plant file's own), or an inline TOML table
    such as ``{kind = "constant", value = [0.3]}`` with the keys of a ``[schedule]`` table
    (a samples file is taken relative to the working directory). The switch period is the
    plant's unless the table gives one."""
    import tomllib

    from lpvctrl.model.plantopts import SCHEDULE_KINDS, default_schedule_spec, parse_schedule, schedule_spec_for

    text = str(text).strip()
    base = schedule_spec_for(plant)
    box = plant.box
    if text == "plant":
        return base
    if text in SCHEDULE_KINDS:
        if text == "sine":
            table = dict(default_schedule_spec(box).params)
            table = {k: list(v) for k, v in table.items()}
        elif text == "ramp":
            width = box.upper - box.lower
            dur = max([float(w / r) for w, r in zip(width, box.rate) if np.isfinite(r) and r > 0] or [1.0])
            if np.any(box.rate == 0):
                raise ValueError(f"{option}: a ramp needs every parameter's rate bound > 0, got "
                                 f"{box.rate.tolist()}; give a constant for those")
            table = {"start": box.lower.tolist(), "end": box.upper.tolist(), "duration": dur}
        elif text == "samples":
            raise ValueError(f"{option}: samples need data: {{kind = \"samples\", file = \"rho.csv\"}}")
        else:
            table = {}
        table["kind"] = text
    elif text.startswith("{"):
        try:
            table = tomllib.loads(f"schedule = {text}")["schedule"]
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{option}: not a TOML inline table ({exc}); expected e.g. "
                             f"'{{kind = \"constant\", value = [0.3]}}'") from None
    else:
        raise ValueError(f"{option}: expected plant, one of {list(SCHEDULE_KINDS)} or an inline TOML table "
                         f"'{{kind = ..., ...}}', got {text!r}")
    table.setdefault("switch_period", base.switch_period)
    from lpvctrl.model.plantfile import read_samples

    try:
        return parse_schedule(table, box, base_dir=None, reader=read_samples)
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from None


def schedule_from_functions(fn: Callable, dfn: Callable, names: Sequence[str], description: str = "") -> Schedule:
    """A user schedule: fn(t) -> (s,) and its derivative dfn(t) -> (s,)."""
    if not callable(fn) or not callable(dfn):
        raise ValueError(f"schedule: expected callables fn, dfn, given {type(fn).__name__}, {type(dfn).__name__}")
    return Schedule(fn, dfn, tuple(names), description or "user function")


def constant_schedule(values: Sequence[float], names: Sequence[str]) -> Schedule:
    """rho(t) = values (s,) for all t."""
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.size != len(names):
        raise ValueError(f"schedule: expected {len(names)} values for {list(names)}, given {v.size}")

    def fn(t):
        t = np.asarray(t, dtype=float)
        return np.broadcast_to(v, t.shape + v.shape).copy()

    def dfn(t):
        t = np.asarray(t, dtype=float)
        return np.zeros(t.shape + v.shape)

    return Schedule(fn, dfn, tuple(names), f"constant {v.tolist()}")


# ============================================================================ switching
#: Thresholds of the paper's (46) (two topologies) and (52) (three topologies) on phi ~ U(0, 1).
PAPER_THRESHOLDS = {2: (0.5,), 3: (0.33, 0.67)}


@dataclass(frozen=True)
class Switching:
    """Piecewise-constant switching signal.

    times: (K,) strictly increasing switch instants with times[0] the start; modes: (K,) int
    in [0, m); sigma(t) = modes[k] for times[k] <= t < times[k+1] (and modes[0] before times[0]).
    """

    times: np.ndarray
    modes: np.ndarray
    m: int
    description: str = ""

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float).reshape(-1)
        k = np.asarray(self.modes).reshape(-1)
        if t.size == 0 or t.size != k.size:
            raise ValueError(f"switching: expected equally many times and modes (>= 1), given {t.size}, {k.size}")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("switching.times: expected finite, strictly increasing switch times")
        if not np.all(k == np.round(k)):
            raise ValueError(f"switching.modes: expected integer topology indices, given {k.tolist()[:10]}")
        k = k.astype(np.int64)
        if int(self.m) < 1 or k.min() < 0 or k.max() >= int(self.m):
            bad = int(k[(k < 0) | (k >= int(self.m))][0]) if int(self.m) >= 1 else None
            raise ValueError(f"switching.modes: expected indices in [0, {int(self.m) - 1}] (the pattern family "
                             f"has m = {int(self.m)} topologies), given {bad}")
        t.setflags(write=False)
        k.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "modes", k)
        object.__setattr__(self, "m", int(self.m))

    def sigma(self, t) -> np.ndarray | int:
        """sigma at t (scalar -> int, (T,) -> (T,) int)."""
        idx = np.searchsorted(self.times, np.asarray(t, dtype=float), side="right") - 1
        out = self.modes[np.clip(idx, 0, None)]
        return int(out) if np.ndim(out) == 0 else out

    def check_family(self, m: int) -> None:
        """Raise ValueError if a mode is outside a family of m topologies."""
        if self.modes.max() >= m:
            raise ValueError(f"switching: schedule uses topology {int(self.modes.max())}, outside the family "
                             f"of m = {m} patterns (expected indices 0..{m - 1})")


def paper_switching(m: int, period: float, duration: float,
                    rng: np.random.Generator | int | None = None, t0: float = 0.0) -> Switching:
    """The paper's (46) (m = 2) / (52) (m = 3): every ``period`` s draw phi ~ U(0, 1) and pick
    the topology by the thresholds PAPER_THRESHOLDS[m] (phi <= 0.5 -> 0 else 1; or phi <= 0.33
    -> 0, <= 0.67 -> 1, else 2). The paper does not state the resampling period; give it.
    For other m the thresholds are k/m (a uniform choice).
    """
    if not (period > 0 and math.isfinite(period)):
        raise ValueError(f"switching.period: expected a positive resampling period (s), given {period!r}")
    if not (duration >= 0 and math.isfinite(duration)):
        raise ValueError(f"switching.duration: expected a non-negative duration (s), given {duration!r}")
    gen = np.random.default_rng(rng)
    thr = np.asarray(PAPER_THRESHOLDS.get(m, tuple(k / m for k in range(1, m))))
    K = int(math.floor(duration / period)) + 1
    phi = gen.uniform(0.0, 1.0, size=K)
    modes = np.searchsorted(thr, phi, side="left")  # phi <= thr[0] -> 0, ...
    times = t0 + period * np.arange(K)
    name = {2: "(46)", 3: "(52)"}.get(m, f"uniform over {m}")
    return Switching(times, modes, m, f"paper {name}, resampled every {period} s")


def dwell_switching(m: int, min_dwell: float, duration: float,
                    rng: np.random.Generator | int | None = None, mean_extra: float | None = None,
                    t0: float = 0.0) -> Switching:
    """Random switching with dwell times >= min_dwell: dwell = min_dwell + Exp(mean_extra)
    (default mean_extra = min_dwell), and each new topology drawn uniformly among the others."""
    if not (min_dwell > 0 and math.isfinite(min_dwell)):
        raise ValueError(f"switching.min_dwell: expected a positive dwell time (s), given {min_dwell!r}")
    if m < 1:
        raise ValueError(f"switching.m: expected at least one topology, given {m!r}")
    gen = np.random.default_rng(rng)
    extra = min_dwell if mean_extra is None else float(mean_extra)
    times, modes = [t0], [int(gen.integers(m))]
    while times[-1] <= t0 + duration and m > 1:
        times.append(times[-1] + min_dwell + gen.exponential(extra))
        nxt = int(gen.integers(m - 1))
        modes.append(nxt if nxt < modes[-1] else nxt + 1)
    return Switching(np.array(times), np.array(modes), m, f"random, dwell >= {min_dwell} s")


def explicit_switching(times: Sequence[float], modes: Sequence[int], m: int) -> Switching:
    """sigma(t) = modes[k] on [times[k], times[k+1])."""
    return Switching(np.asarray(times, dtype=float), np.asarray(modes), m, "explicit schedule")


def constant_switching(mode: int, m: int) -> Switching:
    return Switching(np.array([0.0]), np.array([mode]), m, f"fixed topology {mode}")


# ============================================================================ disturbances
def _heaviside(t):
    return (np.asarray(t, dtype=float) >= 0).astype(float)


@dataclass(frozen=True)
class _Term:
    profile: Callable  # scalar t -> float
    agents: tuple[int, ...] | None  # None = all
    channels: tuple[int, ...] | None  # None = all
    label: str


@dataclass(frozen=True)
class Disturbance:
    """w(t) = sum_k g_k(t) * mask_k (+ user full function): (N, nw) for scalar t.

    Build with :func:`step`, :func:`pulse`, :func:`disturbance_function`, add with ``+``.
    :meth:`bind` checks agents/channels against (N, nw) and returns a callable t -> (N, nw).
    """

    terms: tuple[_Term, ...] = ()
    full: tuple[Callable, ...] = field(default=())

    def __add__(self, other: "Disturbance") -> "Disturbance":
        return Disturbance(self.terms + other.terms, self.full + other.full)

    @property
    def description(self) -> str:
        parts = [t.label for t in self.terms] + ["user w(t)"] * len(self.full)
        return " + ".join(parts) if parts else "none"

    def bind(self, N: int, nw: int) -> Callable[[float], np.ndarray]:
        """A function t -> w(t): (N, nw), validated for N agents and nw channels."""
        masks, profiles = [], []
        for term in self.terms:
            mask = np.zeros((N, nw))
            ag = range(N) if term.agents is None else term.agents
            ch = range(nw) if term.channels is None else term.channels
            for a in ag:
                if not 0 <= a < N:
                    raise ValueError(f"disturbance.agents: expected indices in [0, {N - 1}], given {a}")
            for c in ch:
                if not 0 <= c < nw:
                    raise ValueError(f"disturbance.channels: expected indices in [0, {nw - 1}] "
                                     f"(the plant has nw = {nw}), given {c}")
            mask[np.ix_(list(ag), list(ch))] = 1.0
            masks.append(mask)
            profiles.append(term.profile)
        full = self.full
        zero = np.zeros((N, nw))

        def w(t: float) -> np.ndarray:
            out = zero.copy()
            for g, mk in zip(profiles, masks):
                a = float(g(t))
                if a:
                    out += a * mk
            for f in full:
                v = np.asarray(f(t), dtype=float)
                if v.shape != (N, nw):
                    raise ValueError(f"disturbance: user w(t) must return shape ({N}, {nw}), returned {v.shape}")
                out += v
            return out

        return w


def _norm_idx(name, idx):
    if idx is None:
        return None
    if isinstance(idx, (int, np.integer)):
        return (int(idx),)
    return tuple(int(i) for i in idx)


def _finite(value, field: str, limit: float = 1e12) -> float:
    """A finite float of magnitude at most ``limit``; ValueError naming ``field`` otherwise (a NaN
    pulse was run and then blamed on divergence)."""
    v = float(value)
    if not (np.isfinite(v) and abs(v) <= limit):
        raise ValueError(f"{field}: expected a finite number of magnitude at most {limit:g}, given {value!r}")
    return v


def step(amplitude: float = 1.0, t_on: float = 0.0, channels=None, agents=None) -> Disturbance:
    """amplitude * H(t - t_on) on the chosen channels and agents (None = all)."""
    a, t0 = _finite(amplitude, "step.amplitude"), _finite(t_on, "step.t_on")
    return Disturbance((_Term(lambda t: a * float(t >= t0), _norm_idx("agents", agents),
                              _norm_idx("channels", channels), f"step {a} at {t0} s"),))


def pulse(amplitude: float = 0.5, t_on: float = 0.0, t_off: float = 5.0, channels=None, agents=None) -> Disturbance:
    """amplitude * (H(t - t_on) - H(t - t_off)); the paper's Example 2 uses 0.5 (H(t) - H(t - 5))."""
    a, t0, t1 = _finite(amplitude, "pulse.amplitude"), _finite(t_on, "pulse.t_on"), _finite(t_off, "pulse.t_off")
    if not t1 > t0:
        raise ValueError(f"pulse.t_off: expected t_off > t_on = {t0}, given {t1}")
    return Disturbance((_Term(lambda t: a * float(t0 <= t < t1), _norm_idx("agents", agents),
                              _norm_idx("channels", channels), f"pulse {a} on [{t0}, {t1}) s"),))


def disturbance_function(fn: Callable, channels=None, agents=None, full: bool = False) -> Disturbance:
    """A user disturbance: scalar profile fn(t) -> float on chosen channels/agents, or
    (full=True) fn(t) -> (N, nw) directly."""
    if not callable(fn):
        raise ValueError(f"disturbance: expected a callable, given {type(fn).__name__}")
    if full:
        return Disturbance((), (fn,))
    return Disturbance((_Term(fn, _norm_idx("agents", agents), _norm_idx("channels", channels),
                              "user profile"),))


def no_disturbance() -> Disturbance:
    return Disturbance()


def parse_disturbance(spec: str | None, channels: str | Sequence[int] | None = None,
                      agents: str | Sequence[int] | None = None) -> Disturbance:
    """A disturbance from a short text: "none", "pulse[:AMP[:T_ON[:T_OFF]]]" (default the
    paper's 0.5 on [0, 5) s) or "step[:AMP[:T_ON]]" (default 1 from 0 s); channels and agents as
    "0,2" or index lists (None: all)."""
    def idx(name, v):
        if v is None or (isinstance(v, str) and v.strip() in ("", "all")):
            return None
        if isinstance(v, str):
            try:
                return [int(p) for p in v.split(",")]
            except ValueError:
                raise ValueError(f"disturbance {name}: expected comma-separated indices like '0,2', given {v!r}") from None
        return [int(p) for p in v]

    ch, ag = idx("channels", channels), idx("agents", agents)
    if spec is None or spec.strip() in ("", "none"):
        return no_disturbance()
    kind, *rest = spec.strip().split(":")
    try:
        nums = [float(p) for p in rest]
    except ValueError:
        raise ValueError(f"disturbance: expected numbers after the kind, e.g. 'pulse:0.5:0:5', given {spec!r}") from None
    if kind == "pulse" and len(nums) <= 3:
        d = [0.5, 0.0, 5.0]
        d[:len(nums)] = nums
        return pulse(d[0], d[1], d[2], channels=ch, agents=ag)
    if kind == "step" and len(nums) <= 2:
        d = [1.0, 0.0]
        d[:len(nums)] = nums
        return step(d[0], d[1], channels=ch, agents=ag)
    raise ValueError(f"disturbance: expected 'none', 'pulse[:AMP[:T_ON[:T_OFF]]]' or 'step[:AMP[:T_ON]]', given {spec!r}")


# ============================================================================ delay profiles
def _as_float(name: str, value, *, lo: float | None = None, hi: float | None = None,
              lo_open: bool = False) -> float:
    """A finite float in [lo, hi] (or (lo, hi] with lo_open), else ValueError naming ``name``."""
    if isinstance(value, bool):
        raise ValueError(f"{name}: expected a number, given {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, given {value!r}") from None
    ok = math.isfinite(v) and (lo is None or (v > lo if lo_open else v >= lo)) and (hi is None or v <= hi)
    if not ok:
        rng_txt = (f"{'(' if lo_open else '['}{lo if lo is not None else '-inf'}, "
                   f"{hi if hi is not None else 'inf'}{']' if hi is not None else ')'}")
        raise ValueError(f"{name}: expected a finite number in {rng_txt}, given {value!r}")
    return v


def _seed_int(rng) -> int:
    """A reproducible integer seed from ``rng: Generator | int | None`` (None: fresh entropy)."""
    if isinstance(rng, np.random.Generator):
        return int(rng.integers(0, 2 ** 63 - 1))
    if rng is None:
        return int(np.random.SeedSequence().entropy % (2 ** 63 - 1))
    if isinstance(rng, bool) or not isinstance(rng, (int, np.integer)) or int(rng) < 0:
        raise ValueError(f"seed: expected a non-negative integer, a numpy Generator or None, given {rng!r}")
    return int(rng)


def _plant_tau(schedule: "Schedule | None", plant_delay, t: np.ndarray, who: str) -> np.ndarray:
    if schedule is None or plant_delay is None:
        raise ValueError(f"{who}: the plant's tau(rho) needs the schedule and the plant's delay "
                         "(pass schedule= and plant_delay=)")
    r, _ = schedule.sample(t)
    return np.asarray(plant_delay.tau(r), dtype=float).reshape(-1)


class DelayProfile:
    """Common interface of the delay profiles tau(t) the simulator accepts (``simulate(delay=)``).

    ``age(t, schedule=, plant_delay=, t0=, side=)`` -> (T,): the delay at times t: (T,) (the
    age of the neighbour sample used at t), right-continuous (``side="right"``) or its left
    limit (``side="left"``: differs only at the jumps of a sample-and-hold profile);
    ``bound(plant_delay)`` -> the certified upper bound on tau(t) (what a certificate's delay
    coverage must contain); ``rate_bounded``: True when tau' < 1 is guaranteed (a certificate
    with Q > 0 applies), False when only an any-rate certificate (MATH §9.1, Q = 0) covers it;
    ``description``: one line for run metadata.
    """

    rate_bounded = False

    def age(self, t, *, schedule=None, plant_delay=None, t0: float = 0.0, side: str = "right") -> np.ndarray:
        raise NotImplementedError

    def bound(self, plant_delay=None) -> float:
        raise NotImplementedError

    @property
    def description(self) -> str:
        return type(self).__name__

    def as_dict(self) -> dict:
        """JSON-able record of the profile (for run metadata)."""
        return {"kind": type(self).__name__, "description": self.description}


@dataclass(frozen=True)
class PlantDelay(DelayProfile):
    """The default: tau(t) = tau(rho_bar(t)) of the plant (affine in the common schedule),
    bounded by the plant's tau_bar, with tau' = grad . rho' < 1 (checked with the plant)."""

    rate_bounded = True

    def age(self, t, *, schedule=None, plant_delay=None, t0: float = 0.0, side: str = "right") -> np.ndarray:
        return _plant_tau(schedule, plant_delay, np.asarray(t, dtype=float).reshape(-1), "delay")

    def bound(self, plant_delay=None) -> float:
        if plant_delay is None:
            raise ValueError("delay: the plant's delay bound needs plant_delay=")
        return float(plant_delay.tau_bar)

    @property
    def description(self) -> str:
        return "plant tau(rho_bar(t))"


@dataclass(frozen=True)
class ConstantDelay(DelayProfile):
    """tau(t) = tau for all t (rate 0, so a Q > 0 certificate applies)."""

    tau: float
    rate_bounded = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "tau", _as_float("delay.tau", self.tau, lo=0.0))

    def age(self, t, *, schedule=None, plant_delay=None, t0: float = 0.0, side: str = "right") -> np.ndarray:
        return np.full(np.asarray(t, dtype=float).size, self.tau)

    def bound(self, plant_delay=None) -> float:
        return self.tau

    @property
    def description(self) -> str:
        return f"constant tau = {self.tau} s"

    def as_dict(self) -> dict:
        return {"kind": "ConstantDelay", "tau": self.tau, "description": self.description}


@dataclass(frozen=True)
class FunctionDelay(DelayProfile):
    """A user delay tau(t) = fn(t) with a declared bound, for falsifiers (adversarial sawtooth,
    chirps of the delay, ...). fn takes an array t: (T,) and returns (T,) (or a scalar t and
    returns a float; the array form is tried first). Values are checked to lie in [0, bound]
    on every time the simulator uses. Jumps of fn are taken right-continuous (a step ending on
    a jump sees the new value); for exact sample-and-hold use :class:`SampledExchange`.
    ``rate_bounded``: declare True only if |tau'| < 1 holds for fn (default False: any rate)."""

    fn: Callable
    tau_bound: float
    label: str = "user tau(t)"
    rate_bounded: bool = False

    def __post_init__(self) -> None:
        if not callable(self.fn):
            raise ValueError(f"delay.fn: expected a callable t -> tau, given {type(self.fn).__name__}")
        object.__setattr__(self, "tau_bound", _as_float("delay.tau_bound", self.tau_bound, lo=0.0))
        object.__setattr__(self, "rate_bounded", bool(self.rate_bounded))

    def age(self, t, *, schedule=None, plant_delay=None, t0: float = 0.0, side: str = "right") -> np.ndarray:
        t = np.asarray(t, dtype=float).reshape(-1)
        try:
            v = np.asarray(self.fn(t), dtype=float)
            v = np.broadcast_to(v, t.shape).astype(float) if v.size in (1, t.size) else None
        except (TypeError, ValueError):
            v = None
        if v is None:
            v = np.array([float(self.fn(float(ti))) for ti in t])
        if not np.all(np.isfinite(v)):
            k = int(np.argmax(~np.isfinite(v)))
            raise ValueError(f"delay: {self.label} returned {v[k]!r} at t = {t[k]:.6g}; expected a finite delay")
        return v

    def bound(self, plant_delay=None) -> float:
        return self.tau_bound

    @property
    def description(self) -> str:
        return f"{self.label} (bound {self.tau_bound} s)"

    def as_dict(self) -> dict:
        return {"kind": "FunctionDelay", "tau_bound": self.tau_bound, "label": self.label,
                "rate_bounded": self.rate_bounded, "description": self.description}


@dataclass(frozen=True)
class SampledExchange(DelayProfile):
    """Sampled neighbour exchange: the age of the newest delivered sample (MATH §9.1).

    Every agent broadcasts its state synchronously at the send instants s_k = t0 + k h_s
    (k = 0, 1, ...). Round k arrives at a_k = s_k + tau_c(k) + j_k, with transport delay
    tau_c (a constant ``transport``, or with ``transport=None`` the plant's tau(rho_bar(s_k))
    evaluated at the send time) and jitter j_k ~ U[0, J]. A round is lost with probability
    ``packet_loss`` P, but never more than ``max_losses`` K rounds in a row (round K+1 of a
    streak is delivered). A lost round is lost for the whole network, so every link carries
    the same age and the network stays decomposable (one common tau(t), as MATH §3 and §9.1
    assume); per-link loss would give each link its own delay and break the decomposition.

    The receiver uses the newest delivered sample (the largest send time among the rounds
    arrived by t, so a late, jittered round never replaces a newer one), so the delay is the
    age tau(t) = t - t_k(t), a sawtooth of slope 1 dropping at each useful arrival. Before the
    first arrival the receiver holds round -1, sent at t0 - h_s from the initial history.
    It is bounded by (see :attr:`tau_bar_eff`)

        tau(t) < max tau_c + J + (K + 1) h_s

    (every delivered round sent by t - max tau_c - J has arrived by t, and one of the K + 1
    newest such rounds is delivered); the supremum is approached after a K-streak followed by a
    round with the largest transport delay and jitter. The rate is 1 between arrivals with
    downward jumps, so only an any-rate certificate (MATH §9.1, Q = 0) covers it.

    The draws are fixed by ``seed`` (``Generator | int | None``; a Generator or None is turned
    into an integer seed at construction, recorded in :meth:`as_dict`); losses and jitter use
    two independent streams, prefix-consistent: a longer horizon extends the same rounds.
    """

    period: float
    transport: float | None = 0.0
    packet_loss: float = 0.0
    max_losses: int = 0
    jitter: float = 0.0
    seed: np.random.Generator | int | None = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "period", _as_float("exchange.period", self.period, lo=0.0, lo_open=True))
        if self.transport is not None:
            object.__setattr__(self, "transport", _as_float("exchange.transport", self.transport, lo=0.0))
        object.__setattr__(self, "packet_loss", _as_float("exchange.packet_loss", self.packet_loss, lo=0.0, hi=1.0))
        K = self.max_losses
        if isinstance(K, bool) or not isinstance(K, (int, np.integer)) or int(K) < 0:
            raise ValueError(f"exchange.max_losses: expected a non-negative integer (losses in a row), given {K!r}")
        object.__setattr__(self, "max_losses", int(K))
        if self.packet_loss > 0 and self.max_losses == 0:
            raise ValueError(f"exchange.max_losses: packet_loss = {self.packet_loss} needs max_losses >= 1 "
                             "(the certified bound needs a finite number of losses in a row), given 0")
        object.__setattr__(self, "jitter", _as_float("exchange.jitter", self.jitter, lo=0.0))
        object.__setattr__(self, "seed", _seed_int(self.seed))

    # -- bound ---------------------------------------------------------------------------
    @property
    def tau_bar_eff(self) -> float:
        """max tau_c + J + (K + 1) h_s (MATH §9.1, with jitter); needs a constant transport
        delay (for the plant's tau(rho) use :meth:`bound` with the plant's delay)."""
        if self.transport is None:
            raise ValueError("exchange.tau_bar_eff: transport delay is the plant's tau(rho); "
                             "use bound(plant.delay) (max tau_c = the plant's tau_bar)")
        return self.transport + self.jitter + (self.max_losses + 1) * self.period

    def bound(self, plant_delay=None) -> float:
        """tau_bar_eff with max tau_c = the constant transport, or the plant's tau_bar."""
        if self.transport is not None:
            return self.tau_bar_eff
        if plant_delay is None:
            raise ValueError("exchange.bound: the transport delay is the plant's tau(rho); pass plant_delay=")
        return float(plant_delay.tau_bar) + self.jitter + (self.max_losses + 1) * self.period

    # -- the rounds ----------------------------------------------------------------------
    def _streams(self):
        ss = np.random.SeedSequence(self.seed)
        return [np.random.default_rng(s) for s in ss.spawn(2)]

    def delivered(self, n_rounds: int) -> np.ndarray:
        """Delivered flags (n_rounds,) bool of rounds 0..n_rounds-1 (at most K lost in a row)."""
        n = int(n_rounds)
        if n <= 0:
            return np.zeros(0, dtype=bool)
        r_loss, _ = self._streams()
        lost = r_loss.random(n) < self.packet_loss
        if self.packet_loss > 0:
            streak = 0
            for k in range(n):  # enforce the streak bound: round K+1 of a streak goes through
                if lost[k]:
                    if streak >= self.max_losses:
                        lost[k] = False
                        streak = 0
                    else:
                        streak += 1
                else:
                    streak = 0
        return ~lost

    def rounds(self, t_end: float, *, t0: float = 0.0, schedule=None, plant_delay=None):
        """Rounds 0..R-1 with s_k <= t_end: (send (R,), arrival (R,), delivered (R,) bool)."""
        t_end, t0 = float(t_end), float(t0)
        R = max(0, int(math.floor((t_end - t0) / self.period + 1e-9)) + 1)
        send = t0 + self.period * np.arange(R)
        if self.transport is None:
            tc = _plant_tau(schedule, plant_delay, send, "exchange") if R else np.zeros(0)
        else:
            tc = np.full(R, self.transport)
        _, r_jit = self._streams()
        jit = r_jit.uniform(0.0, self.jitter, size=R) if self.jitter > 0 else np.zeros(R)
        return send, send + tc + jit, self.delivered(R)

    def age(self, t, *, schedule=None, plant_delay=None, t0: float = 0.0, side: str = "right") -> np.ndarray:
        """Exact age tau(t) = t - t_k(t) at times t: (T,) (t >= t0), vectorised. side="right":
        rounds arrived at or before t count (right-continuous); "left": only those before t."""
        if side not in ("right", "left"):
            raise ValueError(f"side: expected 'right' or 'left', given {side!r}")
        t = np.asarray(t, dtype=float).reshape(-1)
        if t.size == 0:
            return np.zeros(0)
        send, arr, ok = self.rounds(float(t.max()), t0=t0, schedule=schedule, plant_delay=plant_delay)
        send, arr = send[ok], arr[ok]
        order = np.argsort(arr, kind="stable")
        a_sorted = arr[order]
        newest = np.maximum.accumulate(send[order]) if send.size else send
        idx = np.searchsorted(a_sorted, t, side=side) - 1
        held = np.where(idx >= 0, newest[np.clip(idx, 0, None)] if newest.size else 0.0, float(t0) - self.period)
        return t - held

    @property
    def description(self) -> str:
        tc = "plant tau(rho) at send" if self.transport is None else f"{self.transport} s"
        return (f"sampled exchange every {self.period} s, transport {tc}, loss {self.packet_loss} "
                f"(<= {self.max_losses} in a row), jitter {self.jitter} s, seed {self.seed}")

    def as_dict(self) -> dict:
        return {"kind": "SampledExchange", "period": self.period, "transport": self.transport,
                "packet_loss": self.packet_loss, "max_losses": self.max_losses, "jitter": self.jitter,
                "seed": self.seed, "description": self.description}


# ============================================================================ per-agent scheduling
@dataclass(frozen=True)
class RhoOffsets:
    """Piecewise-constant per-agent scheduling offsets delta_i(t) (MATH §9.3): agent i's plant
    runs on rho_bar(t) + delta_i(t). times: (K,) strictly increasing; values: (K, N, s);
    delta(t) = values[k] for times[k] <= t < times[k+1] (values[0] before times[0]).
    The simulator holds delta over each step at its value at the step start (like sigma), so
    jumps on the step grid are integrated exactly."""

    times: np.ndarray
    values: np.ndarray
    description: str = "explicit offsets"

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float).reshape(-1)
        v = np.asarray(self.values, dtype=float)
        if t.size == 0 or v.ndim != 3 or v.shape[0] != t.size:
            raise ValueError(f"rho_offsets: expected times (K,) and values (K, N, s) with K >= 1, "
                             f"given times {t.shape}, values {v.shape}")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("rho_offsets.times: expected finite, strictly increasing times")
        if not np.all(np.isfinite(v)):
            raise ValueError("rho_offsets.values: expected finite offsets")
        t.setflags(write=False)
        v = v.copy()
        v.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)

    @property
    def N(self) -> int:
        return int(self.values.shape[1])

    @property
    def s(self) -> int:
        return int(self.values.shape[2])

    def piece(self, t) -> np.ndarray:
        """Index of the piece in force at t (scalar or (T,))."""
        return np.clip(np.searchsorted(self.times, np.asarray(t, dtype=float), side="right") - 1, 0, None)

    def __call__(self, t) -> np.ndarray:
        """delta(t): scalar t -> (N, s); (T,) -> (T, N, s)."""
        return self.values[self.piece(t)]

    def max_abs(self) -> np.ndarray:
        """max_i,t |delta_ij|: (s,)."""
        return np.abs(self.values).max(axis=(0, 1))


def random_offsets(N: int, bound, period: float, duration: float,
                   rng: np.random.Generator | int | None = None, t0: float = 0.0) -> RhoOffsets:
    """Seeded piecewise-constant offsets: every ``period`` s each agent draws delta_ij ~
    U[-D_j, D_j] independently (bound: D (s,) or a scalar for s = 1)."""
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
        raise ValueError(f"rho_offsets.N: expected a positive number of agents, given {N!r}")
    D = np.atleast_1d(np.asarray(bound, dtype=float)).reshape(-1)
    if D.size == 0 or not np.all(np.isfinite(D)) or np.any(D < 0):
        raise ValueError(f"rho_mismatch: expected non-negative finite bounds D_j, given {np.asarray(bound).tolist()}")
    period = _as_float("mismatch_period", period, lo=0.0, lo_open=True)
    duration = _as_float("duration", duration, lo=0.0)
    gen = np.random.default_rng(rng)
    K = int(math.floor(duration / period + 1e-9)) + 1
    vals = gen.uniform(-1.0, 1.0, size=(K, int(N), D.size)) * D
    return RhoOffsets(t0 + period * np.arange(K), vals,
                      f"random U[-D, D], D = {D.tolist()}, redrawn every {period} s")


__all__ += ["DelayProfile", "PlantDelay", "ConstantDelay", "FunctionDelay", "SampledExchange",
            "RhoOffsets", "random_offsets"]
