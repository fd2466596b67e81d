"""The N-agent networked closed loop (plant (1) + distributed controller (12)-(14)) as a DDE.

State of agent i: plant x_i (n,) and controller x_k,i (n,); stacked Z = [X | XK]: (N, 2n).
With the current topology P = P^sigma(t), rho = rho(t), tau = tau(rho(t)) and w = w(t) (N, nw):

    y  = X Ca21' + Xd Ca22' + W Da21' + P (X Cb21' + Xd Cb22' + W Db21')        (plant measurement)
    u  = XK Ca' + Da y + P (XKd Cb')                                             (controller output)
    x' = X Aa1' + Xd Aa2' + W Ba1' + u Ba2' + P (X Ab1' + Xd Ab2' + W Bb1' + u Bb2')
    xk'= XK Ma' + y Ba' + P (XKd Mb')
    z  = X Ca11' + Xd Ca12' + W Da11' + u Da12' + P (X Cb11' + ...)

where Xd = X(t - tau), XKd = XK(t - tau) (row-per-agent convention: ``X M'`` is M applied to
every agent). Agent i's controller reads only y_i, its own x_k,i, and x_k,j(t - tau) for the j
with P_ij != 0 (:meth:`Network.neighbours`); the neighbour exchange is a sparse product
(scipy.sparse CSR), so the cost per step is linear in N for sparse patterns.

The map [Z, Zd, W] -> [x', xk', u, y, z] is linear with coefficients polynomial (degree <= 3)
in rho (products of at most three affine factors). It is compiled once: fitted exactly on
polynomial coefficients and checked against direct evaluation, so each stage costs one small
tensordot plus a few (N, .) x (., .) products and one sparse product.

Delay profiles and per-agent scheduling (issues 9, 11; MATH §9.1, §9.3)
-----------------------------------------------------------------------
``simulate(delay=)`` takes any :class:`lpvctrl.netsim.signals.DelayProfile`: the plant's
tau(rho_bar(t)) (default), a constant, a user function (falsifiers), or a
:class:`~lpvctrl.netsim.signals.SampledExchange` (broadcast every h_s, transport delay,
whole-network packet loss with at most K losses in a row, jitter), whose delay is the age of the
newest delivered sample: Xd = X(t_k(t)), read from the history buffer at the send instant. One
common tau(t) for every link keeps the network decomposable. ``rho_offsets=`` runs agent i's
plant (and with ``controller_rho="own"`` its controller) on rho_bar(t) + delta_i(t); the
compiled map is then replaced by :meth:`Network.evaluate_agents`, a staged map (y, then
[u, xk'], then [x', z]) whose coefficients, affine in rho, are applied per agent with one
matrix product per stage ([V, rho_1 V, ..., rho_s V] @ S); neighbour sums are formed first and
multiplied by the receiver's coefficients. The delay uses rho_bar.

Integrator
----------
Classic fourth-order Runge-Kutta with a fixed step h. Delayed values come from one
:class:`lpvctrl.netsim.delaybuffer.DelayBuffer` of Z with cubic Hermite interpolation (the derivative
at each step point is pushed too; it is the next step's first stage, "first same as last"), so
the delayed values are O(h^4) accurate and the scheme keeps order 4 on smooth solutions
(measured in tests/test_netsim.py). sigma(t) is held over each step at its value at the step
start, so switch instants are rounded up to the step grid (exact when the switching period is
a multiple of h); the derivative pushed at a step's end uses the step's own topology (the
left limit), and the next step restarts from the new topology's derivative.

Delays shorter than the step (the unicycle's tau = 0.09 |cos 5t| reaches 0): a stage at time
t_s may need Z(t_s - tau) with t_s - tau later than the last accepted point t_n. Then the last
interval's Hermite cubic is continued past t_n (at most one step); for a smooth solution this
is O(h^4) accurate, the scheme stays explicit and linear, and at tau = 0 it reduces to the
undelayed RK4 with extrapolated coupling values (measured order ~4 with tau = 0.09 sin^2 t,
tests/test_netsim.py). Derivative jumps that fall between grid points (a kink of the initial
history at t0 carried forward by a time-varying delay, kinks of tau such as |cos 5t|) are not
tracked; each costs one locally lower-order step, as for any fixed-step DDE scheme without
discontinuity tracking. Steps are validated before anything runs:
``h <= tau_bar / 4`` (the history buffer resolves the delay) and ``h * r <= 2.5`` with r the
largest |eigenvalue| of the frozen closed loop at the box vertices (inside RK4's stability region).

The code lives in four modules: :mod:`lpvctrl.netsim.compiled` (the topology families and the
compiled :class:`Network`), :mod:`lpvctrl.netsim.integrator` (:func:`simulate`, the RK4 steps),
:mod:`lpvctrl.netsim.result` (:class:`SimResult`, the run file) and this one, the one-call runs
(:func:`run`, :func:`run_to_file`, :func:`controller_for`); every public name is importable from here.
"""

from __future__ import annotations

import json  # noqa: F401  (re-exported for older callers)
import math
from pathlib import Path

import numpy as np

from lpvctrl.model.patterns import circulant_eigenvalues  # noqa: F401  (re-exported)
from lpvctrl.netsim.compiled import Network, circulant_family, network_patterns, sparse_circulant
from lpvctrl.netsim.delaybuffer import DelayBuffer  # noqa: F401  (re-exported)
from lpvctrl.netsim.integrator import DivergenceError, check_step, default_step, simulate
from lpvctrl.netsim.result import RESULT_FIELDS, SimResult, load_run
from lpvctrl.netsim.signals import (  # noqa: F401  (re-exported)
    DelayProfile, Disturbance, PlantDelay, RhoOffsets, SampledExchange, Schedule, Switching,
)

__all__ = [
    "Network", "SimResult", "DivergenceError", "simulate", "sparse_circulant", "circulant_family",
    "network_patterns", "load_run", "default_step", "check_step", "run", "run_to_file", "controller_for",
    "RESULT_FIELDS",
]


# ============================================================================ one-call runs
def run(plant, controller, *, duration: float, agents: int | None = None,
        seed: np.random.Generator | int | None = None, schedule: Schedule | None = None,
        switching: Switching | None = None, switch_period: float | None = None,
        min_dwell: float | None = None, disturbance: Disturbance | None = None,
        step: float | None = None, initial: str | np.ndarray = "random", record_every: int = 1,
        progress: bool = False, delay: DelayProfile | None = None, rho_offsets=None,
        rho_mismatch=None, mismatch_period: float = 1.0, controller_rho: str = "own") -> SimResult:
    """Build the network for ``agents`` agents and simulate it, validating everything first.

    schedule: a Schedule, or a :class:`lpvctrl.model.plantopts.ScheduleSpec`; default the plant
    file's ``[schedule]`` or the default of its box (:func:`lpvctrl.netsim.signals.plant_schedule`);
    switching: explicit, else drawn from ``seed`` as the paper's (46)/(52) every ``switch_period``
    seconds (default: the schedule spec's switch period: the plant file's, else 1 s), or with
    ``min_dwell`` if given;
    initial: "random" (x uniform in [-1, 1] per agent and component from ``seed``, xk = 0, as a
    constant history), "zero", or an (N, n) array. delay, rho_offsets, controller_rho: see
    :func:`simulate`; rho_mismatch: D (s,) (or a scalar for s = 1) draws seeded random
    piecewise-constant offsets delta_ij ~ U[-D_j, D_j] redrawn every ``mismatch_period`` s
    (:func:`lpvctrl.netsim.signals.random_offsets`; not with rho_offsets). The random draws
    are, in order: the switching signal, the initial state, then the mismatch offsets; the same
    seed gives the same run (a SampledExchange carries its own seed).
    """
    from lpvctrl.model.plantopts import ScheduleSpec, schedule_spec_for
    from lpvctrl.netsim.signals import dwell_switching, paper_switching, random_offsets, schedule_from_spec

    if not (isinstance(duration, (int, float, np.floating)) and math.isfinite(duration) and duration >= 0):
        raise ValueError(f"duration: expected a non-negative number of seconds, given {duration!r}")
    pats, eig, pdesc = network_patterns(plant, agents)
    net = Network(plant, controller, pats, eig)
    h = default_step(net) if step is None else step
    check_step(net, h)
    spec = schedule if isinstance(schedule, ScheduleSpec) else schedule_spec_for(plant)
    sched = schedule if isinstance(schedule, Schedule) else schedule_from_spec(spec, plant.box)
    rng = np.random.default_rng(seed)
    per = None
    if switching is None:
        if min_dwell is not None:
            switching = dwell_switching(net.m, float(min_dwell), duration, rng)
        else:
            per = float(switch_period if switch_period is not None else spec.switch_period)
            switching = paper_switching(net.m, per, duration, rng)
    if isinstance(initial, str):
        if initial == "random":
            x0 = rng.uniform(-1.0, 1.0, size=(net.N, net.n))
        elif initial == "zero":
            x0 = np.zeros((net.N, net.n))
        else:
            raise ValueError(f"initial: expected 'random', 'zero' or an (N, n) array, given {initial!r}")
    else:
        x0 = np.asarray(initial, float)
        if x0.shape != (net.N, net.n):
            raise ValueError(f"initial: expected shape ({net.N}, {net.n}), given {x0.shape}")
    if rho_mismatch is not None:
        if rho_offsets is not None:
            raise ValueError("rho_mismatch: give either rho_mismatch (random offsets) or rho_offsets, not both")
        D = np.atleast_1d(np.asarray(rho_mismatch, float)).reshape(-1)
        if D.size != plant.box.s:
            raise ValueError(f"rho_mismatch: expected {plant.box.s} bounds, one per parameter {list(plant.params)}, "
                             f"given {D.size}: {D.tolist()}")
        rho_offsets = random_offsets(net.N, D, mismatch_period, duration, rng)
    seed_meta = seed if isinstance(seed, (int, np.integer)) or seed is None else "generator"
    return simulate(net, sched, switching, duration, step=h, disturbance=disturbance, x0=x0,
                    record_every=record_every, progress=progress, delay=delay, rho_offsets=rho_offsets,
                    controller_rho=controller_rho,
                    meta={"seed": None if seed_meta is None else (int(seed_meta) if not isinstance(seed_meta, str) else seed_meta),
                          "patterns": pdesc, "initial": initial if isinstance(initial, str) else "array",
                          # what a certificate's eigenvalue range must contain (lpvctrl.netsim.coverage)
                          "pattern_eigenvalues": [float(np.min(net.eigenvalues)), float(np.max(net.eigenvalues))],
                          "schedule": sched.description or "user schedule", "switch_period": per,
                          "controller_source": str(dict(controller.info).get("source", "file"))})


def controller_for(spec: str | Path, plant):
    """The controller named by ``spec`` ("published" or a controller JSON path), checked against
    the plant (dimensions and parameter names); ValueError otherwise."""
    from lpvctrl.model.controller import load_controller
    from lpvctrl.paper.published import published_for

    if str(spec) == "published":
        ctrl = published_for(plant)
    else:
        ctrl = load_controller(spec)
    ctrl.check_plant(plant)
    return ctrl


def published_certified(ctrl, plant):
    """The paper's published gains ``ctrl`` with their whole-box certificate on ``plant`` attached
    (:func:`lpvctrl.certify.certify`: about a second, its LMIs re-checked at the shipped witnesses),
    so that a run of them can say what the certificate covers; the gains as they are if it does not
    pass (the run then says no certificate covers it)."""
    import dataclasses

    from lpvctrl.certify.certificate import certify
    from lpvctrl.lmi.synthesis import points_per_axis

    prov = ctrl.provenance
    c = certify(plant, ctrl, synthesis_points_per_axis=points_per_axis(plant, prov.mode, prov.grid))
    if not c.passed:
        return ctrl
    info = dict(ctrl.info, certificate=c.to_dict(), coverage=c.coverage.to_dict())
    return dataclasses.replace(ctrl, gamma=float(c.gamma_certified), info=info)


def run_to_file(plant_spec: str | Path, controller_spec: str | Path, out: str | Path, *,
                rerun: str | Path | None = None, disturbance: str | None = "none",
                disturbance_channels=None, disturbance_agents=None, schedule_option: str | None = None,
                **kw) -> SimResult:
    """Load plant and controller, validate, run (:func:`run`), then write ``out`` (.npz,
    atomically) and optionally a rerun recording. A run that fails writes nothing.
    schedule_option: a ``--schedule`` value (:func:`lpvctrl.netsim.signals.parse_schedule_option`)
    overriding the plant file's ``[schedule]``. The run file's meta holds ``certificate_coverage``:
    the run against the controller's certificate (:func:`lpvctrl.netsim.coverage.run_coverage`;
    the published gains certified here first, :func:`published_certified`)."""
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim.signals import parse_disturbance

    out = Path(out)
    if out.suffix != ".npz":
        raise ValueError(f"out: expected a .npz file name, given {str(out)!r}")
    if rerun is not None and Path(rerun).suffix != ".rrd":
        raise ValueError(f"rerun: expected a .rrd file name, given {str(rerun)!r}")
    plant = load_plant(plant_spec)
    ctrl = controller_for(controller_spec, plant)
    dist = parse_disturbance(disturbance, disturbance_channels, disturbance_agents)
    if schedule_option is not None:
        from lpvctrl.netsim.signals import parse_schedule_option

        kw["schedule"] = parse_schedule_option(schedule_option, plant)
    res = run(plant, ctrl, disturbance=dist, **kw)
    res.meta["controller_spec"] = str(controller_spec) if str(controller_spec) == "published" else Path(controller_spec).name
    from lpvctrl.netsim.coverage import run_coverage

    if str(controller_spec) == "published":  # the paper's gains carry no certificate: certify them here
        ctrl = published_certified(ctrl, plant)
    res.meta["certificate_coverage"] = run_coverage(res, ctrl)  # the run against its certificate, in the file
    res.save(out)
    if rerun is not None:
        from lpvctrl.netsim.recording import write_recording

        pats, _, _ = network_patterns(plant, res.x.shape[1])
        write_recording(res, rerun, pats, param_names=list(plant.params))
    return res
