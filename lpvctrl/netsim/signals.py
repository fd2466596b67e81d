"""Exogenous signals of the networked closed loop: scheduling rho(t), switching sigma(t), disturbances w(t).

* :class:`Schedule` — rho(t): (s,) and its derivative, with the paper's signals
  (:func:`paper_unicycle`: rho1 = 5 sin t, rho2 = |cos 5t|; :func:`paper_vtol`: rho = sin^2(0.01 t))
  or any user function with its derivative (:func:`schedule_from_functions`).
* :class:`Switching` — sigma(t) in {0, ..., m-1} (0-based index into the pattern family), piecewise
  constant, right-continuous: sigma(t) = modes[k] for times[k] <= t < times[k+1]. Built as the
  paper's (46) / (52) (:func:`paper_switching`: a uniform draw phi ~ U(0, 1) every ``period``
  seconds, compared with thresholds), with a minimum dwell time (:func:`dwell_switching`), or
  from an explicit schedule (:func:`explicit_switching`).
* :class:`Disturbance` — w(t): (N, nw), a sum of terms g(t) * mask, mask (N, nw) selecting the
  chosen agents and channels: :func:`step`, :func:`pulse` (the paper's 0.5 (H(t) - H(t - 5))),
  :func:`disturbance_function` (any scalar profile), or a user function returning (N, nw).

Random constructors take ``rng: numpy.random.Generator | int | None``; the same seed gives the
same signal.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "Schedule", "paper_unicycle", "paper_vtol", "schedule_from_functions", "constant_schedule",
    "paper_schedule",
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


def paper_schedule(plant_name: str) -> Schedule:
    """The paper's schedule for "unicycle" or "vtol"."""
    if plant_name == "unicycle":
        return paper_unicycle()
    if plant_name == "vtol":
        return paper_vtol()
    raise ValueError(f"schedule: no paper schedule for plant {plant_name!r}; expected 'unicycle' or 'vtol' "
                     "(give a schedule explicitly)")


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


def step(amplitude: float = 1.0, t_on: float = 0.0, channels=None, agents=None) -> Disturbance:
    """amplitude * H(t - t_on) on the chosen channels and agents (None = all)."""
    a, t0 = float(amplitude), float(t_on)
    return Disturbance((_Term(lambda t: a * float(t >= t0), _norm_idx("agents", agents),
                              _norm_idx("channels", channels), f"step {a} at {t0} s"),))


def pulse(amplitude: float = 0.5, t_on: float = 0.0, t_off: float = 5.0, channels=None, agents=None) -> Disturbance:
    """amplitude * (H(t - t_on) - H(t - t_off)); the paper's Example 2 uses 0.5 (H(t) - H(t - 5))."""
    a, t0, t1 = float(amplitude), float(t_on), float(t_off)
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
