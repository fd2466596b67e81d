"""Campaign engines: a registry of pure task functions f(scenario, context) -> metrics.

An engine is named in the spec: ``"netsim"`` (built in: :func:`netsim_task`, the N-agent DDE
simulator of :mod:`lpvctrl.netsim`) or ``"python:MODULE:FUNCTION"``, resolved at run time by
import (so lpvctrl never imports the physics package; ``python:sim.campaign:physics_task`` is the
MuJoCo one). A task function carries ``AXES`` ({name: :class:`lpvctrl.campaign.axes.Axis`}) and
``METRICS`` ({name: doc}) attributes, and is called as ``fn(scenario, context, save=None)``:

* ``scenario``: every axis value (a plain dict, see :meth:`CampaignSpec.scenario`), its ``seed``
  included; the result must depend on nothing else (no clock, no global random state), so a
  scenario rerun anywhere gives the same numbers and, with ``save``, the same bytes;
* ``context``: what the spec fixes for all scenarios (plant and controller references), small
  and picklable: workers load and cache the objects themselves;
* ``save``: a file stem; the task then also writes its run there (``.npz``; physics: and ``.mp4``).

It returns ``{metric: float}`` for the metrics it knows. :func:`run_scenario` wraps it for the
runner: the outcome is ``status`` 0 (ran), 1 (diverged: the run blew up, recorded, not an error)
or 2 (failed: the error text is kept), and a failure never escapes.
"""

from __future__ import annotations

import functools
import importlib
import math
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from lpvctrl.campaign.axes import Axis, suggest

__all__ = ["Engine", "resolve_engine", "register_engine", "netsim_task", "run_scenario", "trajectory_metrics",
           "STATUS", "NETSIM_AXES", "NETSIM_METRICS"]

#: scenario outcome codes stored in the results' ``status``
STATUS = {0: "ok", 1: "diverged", 2: "failed", -1: "not run"}

DISTURBANCES = ("none", "pulse", "step", "sine", "chirp")

NETSIM_AXES: dict[str, Axis] = {
    "agents": Axis("int?", "none", "number of agents N ('none': the plant family's N; other N: rings sigma = 1..m)"),
    "seed": Axis("int", 0, "seed of the switching draws and the random initial state"),
    "schedule": Axis("str", "plant", "scheduling signal rho(t): 'plant' (the plant file's [schedule], else the "
                     "default sweep of its box), a kind (constant, sine, ramp, random) or an inline TOML table as "
                     "for lpvctrl simulate --schedule"),
    "switch_period": Axis("float?", "none", "resampling period of the paper's switching (46)/(52), s ('none': "
                          "the plant file's schedule.switch_period, else 1 s)"),
    "min_dwell": Axis("float?", "none", "if set: random switching with this minimum dwell time, s"),
    "duration": Axis("float", 20.0, "simulated time, s"),
    "disturbance": Axis("str", "pulse", "disturbance kind", DISTURBANCES),
    "amplitude": Axis("float", 0.5, "disturbance amplitude"),
    "t_on": Axis("float", 0.0, "disturbance start, s"),
    "width": Axis("float", 5.0, "pulse length, and the active window of sine/chirp, s"),
    "frequency": Axis("float", 1.0, "sine frequency (chirp: start frequency), rad/s"),
    "frequency_end": Axis("float", 10.0, "chirp end frequency, rad/s"),
    "channels": Axis("str", "all", "disturbed channels, 'all' or comma-separated indices like '0,2'"),
    "disturbed_agents": Axis("str", "all", "disturbed agents, 'all' or indices like '0,3'"),
    "initial": Axis("str", "random", "initial state: uniform in [-1, 1] from the seed, or zero", ("random", "zero")),
    "step": Axis("float?", "none", "integration step, s ('none': chosen from the loop)"),
    "record_every": Axis("int", 1, "keep every k-th step in a saved run (metrics use every kept sample)"),
    "delay": Axis("str", "plant", "delay profile: the plant's tau(rho(t)), a sampled exchange (sample-and-hold "
                  "with loss and jitter, lpvctrl.netsim.signals.SampledExchange) or a constant tau",
                  ("plant", "exchange", "constant")),
    "exchange_period": Axis("float", 0.05, "sampled exchange: send period h_s, s"),
    "transport": Axis("float?", "none", "sampled exchange: transport delay, s ('none': the plant's tau(rho) at send)"),
    "packet_loss": Axis("float", 0.0, "sampled exchange: probability a round is lost (whole network)"),
    "max_losses": Axis("int", 3, "sampled exchange: at most this many rounds lost in a row"),
    "jitter": Axis("float", 0.0, "sampled exchange: arrival jitter, uniform in [0, J], s"),
    "tau": Axis("float", 0.0, "constant delay tau, s (delay = 'constant')"),
    "rho_mismatch": Axis("float?", "none", "per-agent scheduling offsets uniform in [-D, D] on every parameter "
                         "(MATH 9.3), redrawn every mismatch_period s"),
    "mismatch_period": Axis("float", 1.0, "redraw period of the rho mismatch, s"),
    "controller_rho": Axis("str", "own", "with a mismatch: each controller schedules on its agent's rho ('own') or "
                           "on the common rho ('common')", ("own", "common")),
}

NETSIM_METRICS = {
    "ratio": "||z||_2 / ||w||_2 over the run (nan when w = 0; inf when the run diverged)",
    "z_l2": "||z||_2 over the run (all agents)",
    "w_l2": "||w||_2 over the run (all agents)",
    "peak_z": "max over samples of |z(t)| (2-norm over all agents and channels)",
    "peak_x": "max over samples and agents of |x_i(t)|_inf",
    "settling_time": "last time max_i |x_i(t)| exceeds 2 % of its peak, s (nan: not settled by the end)",
    "consensus_final": "max_i |x_i(T) - mean_j x_j(T)| at the end",
    "t_diverged": "time of divergence, s (nan when the run did not diverge)",
    "covered": "1 if the scenario lies inside what the certificate covers, from a zero initial state (the "
               "campaign's own certificate: the plant's delay tau(rho(t)), a common rho; the controller's: its "
               "recorded coverage), else 0: only covered ratios are bounded by gamma",
    "tau_max": "largest delay the run saw, s",
}


@dataclass(frozen=True)
class Engine:
    """A task function and what it declares: its axes and metrics."""

    name: str
    fn: Callable
    axes: dict[str, Axis]
    metrics: dict[str, str]

    def check(self, spec) -> None:
        """Engine-specific checks of a spec (a task function may carry a ``check(spec)`` attribute)."""
        chk = getattr(self.fn, "check", None)
        if chk is not None:
            chk(spec)


_REGISTRY: dict[str, Engine] = {}


def register_engine(name: str, fn: Callable) -> Engine:
    """Register ``fn`` (with AXES and METRICS attributes) under ``name``."""
    for att in ("AXES", "METRICS"):
        if not isinstance(getattr(fn, att, None), dict):
            raise ValueError(f"engine {name!r}: the task function must carry a dict attribute {att}")
    eng = Engine(name, fn, dict(fn.AXES), dict(fn.METRICS))
    _REGISTRY[name] = eng
    return eng


def resolve_engine(name: str) -> Engine:
    """The engine named ``name``: a registered one ("netsim") or "python:MODULE:FUNCTION" (imported)."""
    if name in _REGISTRY:
        return _REGISTRY[name]
    if not name.startswith("python:"):
        raise ValueError(f"engine: unknown engine {name!r}{suggest(name, _REGISTRY)}; expected one of "
                         f"{sorted(_REGISTRY)} or 'python:MODULE:FUNCTION'")
    parts = name.split(":")
    if len(parts) != 3 or not parts[1] or not parts[2]:
        raise ValueError(f"engine: expected 'python:MODULE:FUNCTION' (e.g. 'python:sim.campaign:physics_task'), "
                         f"given {name!r}")
    try:
        mod = importlib.import_module(parts[1])
    except ImportError as exc:
        raise ValueError(f"engine: cannot import module {parts[1]!r} for {name!r}: {exc}") from None
    fn = getattr(mod, parts[2], None)
    if not callable(fn):
        raise ValueError(f"engine: module {parts[1]!r} has no function {parts[2]!r}")
    return register_engine(name, fn)


# ============================================================================ metrics
def trajectory_metrics(t: np.ndarray, x: np.ndarray, z: np.ndarray | None, z_l2: float, w_l2: float,
                       settle_fraction: float = 0.02) -> dict[str, float]:
    """The common metrics of one run: t (T,), x (T, N, n) agent states, z (T, N, nz) or None."""
    amp = np.abs(x).max(axis=2).max(axis=1)  # (T,) max_i |x_i|_inf
    peak = float(amp.max()) if amp.size else 0.0
    above = np.flatnonzero(amp > settle_fraction * peak) if peak > 0 else np.array([], int)
    if above.size == 0:
        settle = 0.0
    elif above[-1] == amp.size - 1:
        settle = math.nan
    else:
        settle = float(t[above[-1] + 1] - t[0])
    xf = x[-1]
    cons = float(np.abs(xf - xf.mean(axis=0)).max()) if xf.size else 0.0
    out = {"ratio": z_l2 / w_l2 if w_l2 > 0 else math.nan, "z_l2": float(z_l2), "w_l2": float(w_l2),
           "peak_x": peak, "settling_time": settle, "consensus_final": cons, "t_diverged": math.nan}
    out["peak_z"] = float(np.sqrt((z ** 2).sum(axis=(1, 2))).max()) if z is not None and z.size else math.nan
    return out


# ============================================================================ netsim engine
@functools.lru_cache(maxsize=8)
def _plant_and_controller(plant_ref: str, controller_ref: str):
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim.network import controller_for

    plant = load_plant(plant_ref)
    return plant, controller_for(controller_ref, plant)


def _indices(name: str, text: str):
    if text.strip() in ("", "all"):
        return None
    try:
        return [int(p) for p in text.split(",")]
    except ValueError:
        raise ValueError(f"{name}: expected 'all' or comma-separated indices like '0,2', given {text!r}") from None


def netsim_disturbance(sc: dict[str, Any]):
    """The scenario's w(t) (:class:`lpvctrl.netsim.signals.Disturbance`)."""
    from lpvctrl.netsim.signals import disturbance_function, no_disturbance, pulse, step

    ch, ag = _indices("channels", sc["channels"]), _indices("disturbed_agents", sc["disturbed_agents"])
    kind, a, t0, wd = sc["disturbance"], float(sc["amplitude"]), float(sc["t_on"]), float(sc["width"])
    if kind == "none":
        return no_disturbance()
    if kind == "pulse":
        return pulse(a, t0, t0 + wd, channels=ch, agents=ag)
    if kind == "step":
        return step(a, t0, channels=ch, agents=ag)
    f0 = float(sc["frequency"])
    if kind == "sine":
        return disturbance_function(lambda t: a * math.sin(f0 * (t - t0)) if t0 <= t < t0 + wd else 0.0,
                                    channels=ch, agents=ag)
    if kind == "chirp":  # instantaneous frequency f0 -> f1 linearly over the window
        f1 = float(sc["frequency_end"])
        k = (f1 - f0) / wd
        return disturbance_function(
            lambda t: a * math.sin(f0 * (t - t0) + 0.5 * k * (t - t0) ** 2) if t0 <= t < t0 + wd else 0.0,
            channels=ch, agents=ag)
    raise ValueError(f"disturbance: expected one of {list(DISTURBANCES)}, given {kind!r}")


def _opt(v):
    return None if v == "none" else v


def netsim_delay(sc: dict[str, Any]):
    """The scenario's delay profile (None: the plant's tau(rho(t)))."""
    from lpvctrl.netsim.signals import ConstantDelay, SampledExchange

    if sc["delay"] == "plant":
        return None
    if sc["delay"] == "constant":
        return ConstantDelay(float(sc["tau"]))
    if sc["delay"] == "exchange":
        return SampledExchange(period=float(sc["exchange_period"]), transport=_opt(sc["transport"]),
                               packet_loss=float(sc["packet_loss"]),
                               max_losses=int(sc["max_losses"]) if float(sc["packet_loss"]) > 0 else 0,
                               jitter=float(sc["jitter"]), seed=int(sc["seed"]))
    raise ValueError(f"delay: expected 'plant', 'exchange' or 'constant', given {sc['delay']!r}")


def covered(sc: dict[str, Any], coverage: dict | None = None, plant=None) -> bool:
    """Inside what the certificate covers, from a zero initial state (its ratio bounded by gamma).

    coverage None (gamma_certified "certify": the whole-box certificate with tau_dot = grad tau .
    rho_dot and one common rho, MATH §3.4): the plant's delay and no per-agent mismatch. With the
    certificate's recorded ``coverage`` (gamma_certified "controller"; a Coverage dict) and the
    ``plant``: a whole-box certificate; the scenario's delay within its tau_bar at the rate it assumes
    (any rate: also a sampled exchange or a constant delay; grad: the plant's tau(rho(t)), or a
    constant delay where tau_dot_max is 0; a bound d: the plant's delay where |grad| . rate <= d, or a
    constant one); a mismatch within its bound with the controllers on its rho. The schedule is
    inside the box and its rate bounds by construction (a plant file's [schedule] and every
    --schedule value are checked against them when parsed), and the network refuses patterns whose
    eigenvalues leave the plant's range."""
    if sc["initial"] != "zero":
        return False
    mis = _opt(sc["rho_mismatch"])
    mis = 0.0 if mis is None else float(mis)
    if coverage is None:
        return sc["delay"] == "plant" and mis == 0.0
    from lpvctrl.options import DelayRate

    if coverage.get("region") != "whole box":
        return False
    prof = netsim_delay(sc)
    tau_bound = float(plant.delay.tau_bar) if prof is None else float(prof.bound(plant.delay))
    if tau_bound > float(coverage["tau_bar"]) * (1 + 1e-12):
        return False
    rate = DelayRate.parse(coverage["delay_rate"], "coverage.delay_rate")
    if not rate.is_any:
        if sc["delay"] == "exchange":  # sample-and-hold jumps: only an any-rate certificate
            return False
        if rate.is_grad and sc["delay"] == "constant" and float(coverage.get("tau_dot_max") or 0.0) != 0.0:
            return False
        if not rate.is_grad and sc["delay"] == "plant" and \
                float(np.abs(plant.delay.grad) @ plant.box.rate) > float(rate.bound) * (1 + 1e-12):
            return False
    if mis > 0.0:
        dbar = [float(d) for d in coverage["mismatch"]]
        if min(dbar) < mis or str(sc["controller_rho"]) != str(coverage["controller_rho"]):
            return False
    return True


def _certificate_coverage(ctrl, context: dict[str, Any]) -> dict | None:
    """The coverage record of the certificate the campaign's gamma comes from when that is the
    controller's own (context["gamma_source"] == "controller"), else None (the campaign certified
    the controller itself: the first-round coverage)."""
    from lpvctrl.model.controller import recorded_coverage

    return recorded_coverage(ctrl) if context.get("gamma_source") == "controller" else None


def netsim_task(scenario: dict[str, Any], context: dict[str, Any], save: str | None = None) -> dict[str, float]:
    """One network DDE run (:func:`lpvctrl.netsim.network.run`) for ``scenario``; its metrics.

    context: {"plant": plant reference, "controller": controller reference, "gamma_source": the
    spec's gamma_certified source (the coverage ``covered`` is judged by, :func:`covered`)}. With ``save`` the
    run is also written to ``save + '.npz'`` (deterministic bytes: :meth:`SimResult.save`)."""
    from lpvctrl.netsim.network import DivergenceError, run

    plant, ctrl = _plant_and_controller(context["plant"], context["controller"])
    sc = scenario
    dist = netsim_disturbance(sc)
    mis = _opt(sc["rho_mismatch"])
    extra = {}
    if mis is not None and mis > 0:
        extra = {"rho_mismatch": [float(mis)] * len(plant.params), "mismatch_period": float(sc["mismatch_period"]),
                 "controller_rho": sc["controller_rho"]}
    sched = _schedule(context["plant"], sc.get("schedule", "plant"))
    cov = _certificate_coverage(ctrl, context)
    try:
        res = run(plant, ctrl, duration=float(sc["duration"]), agents=_opt(sc["agents"]), seed=int(sc["seed"]),
                  schedule=sched,
                  switch_period=_opt(sc["switch_period"]), min_dwell=_opt(sc["min_dwell"]), disturbance=dist,
                  step=_opt(sc["step"]), initial=sc["initial"], record_every=int(sc["record_every"]),
                  delay=netsim_delay(sc), **extra)
    except DivergenceError as exc:
        m = {k: math.nan for k in NETSIM_METRICS}
        m.update(ratio=math.inf, t_diverged=exc.t, covered=float(covered(sc, cov, plant)))
        m["_diverged"] = True
        return m
    if save is not None:
        res.meta["scenario"] = {k: sc[k] for k in sorted(sc)}
        res.save(str(save) + ".npz")
    m = trajectory_metrics(res.t, res.x, res.z, res.z_l2, res.w_l2)
    m["covered"] = float(covered(sc, cov, plant))
    m["tau_max"] = float(np.max(res.tau)) if res.tau.size else math.nan
    return m


@functools.lru_cache(maxsize=32)
def _schedule(plant_ref: str, text: str):
    """The ScheduleSpec of a scenario's ``schedule`` axis value for the plant."""
    from lpvctrl.model.plantopts import schedule_spec_for
    from lpvctrl.netsim.signals import parse_schedule_option

    from lpvctrl.model.plantfile import load_plant

    p = load_plant(plant_ref)
    return schedule_spec_for(p) if text == "plant" else parse_schedule_option(text, p, option="schedule")


def _axis_values(spec, name: str) -> list:
    """Every value the spec gives axis ``name`` (grid, fixed, random choices), or its default."""
    vals = list(spec.grid.get(name, []))
    if name in spec.fixed:
        vals.append(spec.fixed[name])
    kind, args = spec.random.get(name, (None, []))
    if kind == "choice":
        vals += list(args)
    return vals or [spec.axes[name].default]


def netsim_check(spec) -> None:
    """Before any store exists: the plant loads, the controller fits it, every schedule parses."""
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim.network import controller_for

    where = f"spec {spec.source}"
    try:
        plant = load_plant(spec.resolve(spec.plant))
    except ValueError as exc:
        raise ValueError(f"{where}: plant: {exc}") from None
    try:
        controller_for(spec.resolve(spec.controller), plant)
    except ValueError as exc:
        raise ValueError(f"{where}: controller: {exc}") from None
    for v in _axis_values(spec, "schedule"):
        try:
            _schedule(spec.resolve(spec.plant), v)
        except ValueError as exc:
            raise ValueError(f"{where}: schedule {v!r}: {exc}") from None


netsim_task.check = netsim_check
netsim_task.AXES = NETSIM_AXES
netsim_task.METRICS = NETSIM_METRICS
register_engine("netsim", netsim_task)


# ============================================================================ runner wrapper
def run_scenario(engine_name: str, context: dict, index: int, scenario: dict) -> dict[str, Any]:
    """Run one scenario, never raising: {"index", "status", "error", "metrics", "seconds"}."""
    t = time.perf_counter()
    try:
        eng = resolve_engine(engine_name)
        m = dict(eng.fn(scenario, context))
        status = 1 if m.pop("_diverged", False) else 0
        err = ""
        unknown = set(m) - set(eng.metrics)
        if unknown:
            raise ValueError(f"task returned unknown metrics {sorted(unknown)}; expected {sorted(eng.metrics)}")
    except Exception as exc:  # a failed scenario is recorded, never stops the campaign
        status, m = 2, {}
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" ({tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno})" if tb else ""
        err = f"{type(exc).__name__}: {exc}{where}"
    return {"index": int(index), "status": status, "error": err, "metrics": m,
            "seconds": time.perf_counter() - t}
