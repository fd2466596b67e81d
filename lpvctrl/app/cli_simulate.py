"""argparse wiring for ``lpvctrl simulate`` and ``lpvctrl figures`` (no logic here).

:mod:`lpvctrl.app.cli` calls :func:`add_parsers`, which registers ``simulate`` and ``figures``
on its subparsers; each sets ``func`` to a function of the parsed namespace returning an exit code.
"""

from __future__ import annotations

import argparse
import sys

from lpvctrl.console import progress_option

__all__ = ["add_parsers", "add_simulate_parser", "add_figures_parser"]


MAX_AGENTS = 10**6
#: the most integration steps a run may ask for (--duration / --step), checked before the run
MAX_STEPS = 10**9


def simulation_bytes(T: int, N: int, width: int) -> float:
    """Estimated bytes of a run's recorded arrays (T samples x N agents x width numbers, float64),
    twice over for the copy the .npz writer makes."""
    return 2 * 8.0 * T * N * width


def _check_simulate_args(a: argparse.Namespace) -> None:
    """Everything that can be refused before the run: output locations, numbers, memory."""
    import math

    from lpvctrl.app.flags import check_outputs
    from lpvctrl.lmi.size import memory_limit_bytes

    check_outputs(a, {"out": ".npz", "rerun": ".rrd"})
    if not (math.isfinite(a.duration) and a.duration > 0):
        raise ValueError(f"--duration: expected a positive finite number of seconds, got {a.duration}")
    if a.agents is not None and not 3 <= a.agents <= MAX_AGENTS:
        raise ValueError(f"--agents: expected an integer in [3, {MAX_AGENTS}], got {a.agents}")
    if a.step is not None and not (math.isfinite(a.step) and a.step > 0):
        raise ValueError(f"--step: expected a positive finite step in seconds, got {a.step}")
    if a.record_every < 1:
        raise ValueError(f"--record-every: expected a positive integer, got {a.record_every}")
    for name in ("switch_period", "min_dwell"):
        v = getattr(a, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"--{name.replace('_', '-')}: expected a positive finite number of seconds, got {v}")
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim.network import Network, controller_for, default_step, network_patterns

    from lpvctrl.netsim.signals import parse_schedule_option

    plant = load_plant(a.plant)
    if a.schedule is not None:
        parse_schedule_option(a.schedule, plant)
    ctrl = controller_for(a.controller, plant)
    N = a.agents or plant.patterns.N
    h = a.step
    if h is None:
        pats, eig, _ = network_patterns(plant, a.agents)
        h = default_step(Network(plant, ctrl, pats, eig))
    steps = a.duration / h
    too_many = ValueError(f"--duration: {a.duration:g} s at a step of {h:g} s is {steps:.3g} integration steps, more "
                          f"than the limit of {MAX_STEPS:.0e}; expected a shorter --duration or a larger --step")
    if not math.isfinite(steps):  # --duration 1e308 overflowed the sample count
        raise too_many
    T = int(math.ceil(steps)) // a.record_every + 1
    est = simulation_bytes(T, N, 2 * plant.n + plant.nu + plant.ny + plant.nz + plant.nw)
    limit = memory_limit_bytes()
    if est > limit:
        raise ValueError(
            f"--duration/--agents: {T} samples of {N} agents (step {h:g} s, every {a.record_every}) would need about "
            f"{est / 1e9:.3g} GB, above the limit of {limit / 1e9:.3g} GB; shorten --duration, use fewer --agents, "
            f"raise --record-every, or raise the limit with LPVCTRL_MAX_MEMORY_GB=...")
    if steps > MAX_STEPS:
        raise too_many


def _exchange_and_mismatch(a: argparse.Namespace) -> dict:
    """The delay profile and mismatch options from the parsed flags (ValueError on bad input)."""
    from lpvctrl.app.flags import controller_rho_from_args, exchange_from_args

    kw: dict = {}
    exchange = exchange_from_args(a, None)  # the network simulator's default: the continuous link
    if exchange is not None:
        kw["delay"] = exchange
    if a.rho_mismatch is None:
        for f, v in (("--mismatch-period", a.mismatch_period), ("--controller-rho", a.controller_rho)):
            if v is not None:
                raise ValueError(f"{f}: has no effect without --rho-mismatch D1,D2,...")
    else:
        from lpvctrl.options import OptionError, parse_mismatch

        try:
            D = list(parse_mismatch(a.rho_mismatch, "rho_mismatch"))  # the count is the plant's: checked by the run
        except OptionError as exc:
            raise ValueError(exc.for_flags()) from None
        per = 1.0 if a.mismatch_period is None else a.mismatch_period
        if not (per > 0 and per < float("inf")):
            raise ValueError(f"--mismatch-period: expected a positive period (s), given {a.mismatch_period!r}")
        kw.update(rho_mismatch=D, mismatch_period=per, controller_rho=str(controller_rho_from_args(a)))
    return kw


def _simulate(a: argparse.Namespace) -> int:
    from lpvctrl.netsim.network import DivergenceError, run_to_file

    try:
        extra = _exchange_and_mismatch(a)
        _check_simulate_args(a)
        res = run_to_file(
            a.plant, a.controller, a.out, rerun=a.rerun, disturbance=a.disturbance,
            disturbance_channels=a.disturbance_channels, disturbance_agents=a.disturbance_agents,
            duration=a.duration, agents=a.agents, seed=a.seed, switch_period=a.switch_period,
            min_dwell=a.min_dwell, step=a.step, initial=a.initial, record_every=a.record_every,
            progress=progress_option(a), schedule_option=a.schedule, **extra)
    except (ValueError, DivergenceError) as exc:
        print(f"lpvctrl simulate: error: {exc}", file=sys.stderr)
        return 2
    m = res.meta
    gain = f"||z||/||w|| = {res.gain:.4g}" if res.w_l2 > 0 else "w = 0"
    rec = f", recording {a.rerun}" if a.rerun else ""
    print(f"wrote {a.out}: N = {m['N']}, {m['n_steps']} steps of {m['step']} s, {gain}{rec}")
    rate = "rate < 1" if m["delay_rate_bounded"] else "any rate (needs a Q = 0 certificate, MATH 9.1)"
    sw = (f"switching redrawn every {m['switch_period']} s" if m.get("switch_period") is not None
          else "switching with a minimum dwell")
    print(f"schedule: {m['schedule']}; {sw}")
    print(f"delay: {m['delay']['description']}; max tau = {m['tau_max']:.4g} s <= bound {m['tau_bound']:.4g} s, {rate}")
    if m["rho_offsets"] != "none":
        print(f"per-agent rho: {m['rho_offsets']}; controllers on {m['controller_rho']} rho; "
              f"max |rho_i - rho_bar| = {', '.join(f'{v:.4g}' for v in m['mismatch_max'])}")
    from lpvctrl.netsim.coverage import coverage_lines

    cv = m["certificate_coverage"]
    for line in coverage_lines(cv):
        print(line)
    return 1 if cv["exceeds"] else 0


def add_simulate_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``simulate {unicycle|vtol|PLANT_FILE} --controller FILE.json|published ...``."""
    from lpvctrl.app import flags

    p = subparsers.add_parser(
        "simulate", help="simulate the N-agent networked closed loop (delay, switching, disturbance)",
        description="Simulate the networked closed loop as a delay differential equation (RK4 with "
                    "cubic Hermite history) and write the run as .npz (arrays time first). Every run prints "
                    "what the controller's certificate covers, whether the run stayed inside it, and, inside "
                    "and from a zero initial state, its ||z||/||w|| beside the certified gamma. Exit status: 0 "
                    "(written), 2 (refused, nothing written), 1 (written, but a run inside the certificate "
                    "exceeds its gamma: a counterexample).")
    p.add_argument("plant", help="unicycle, vtol or a plant file (.toml)")
    p.add_argument("--controller", default="published", help="controller JSON file or 'published' (default)")
    p.add_argument("--agents", type=int, default=None,
                   help="number of agents N (default: the plant family's N; other N use rings sigma = 1..m)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated time, s (default 20)")
    flags.add_seed_arguments(p)
    p.add_argument("--out", required=True, help="run file RUN.npz")
    p.add_argument("--schedule", default=None, metavar="SPEC",
                   help="scheduling signal rho(t): constant | sine | ramp | random (defaults from the box and rate "
                        "bounds), or an inline TOML table like '{kind = \"constant\", value = [0.3]}' with the "
                        "keys of a plant file's [schedule] (default: the plant file's [schedule], else a sine "
                        "through the box within its rate bounds; docs/plant-file.md)")
    p.add_argument("--switch-period", type=float, default=None,
                   help="resampling period of the paper's switching (46)/(52), s (default: the plant file's "
                        "schedule.switch_period, else 1 s)")
    p.add_argument("--min-dwell", type=float, default=None, help="random switching with this minimum dwell time, s")
    p.add_argument("--disturbance", default="none",
                   help="none | pulse[:AMP[:T_ON[:T_OFF]]] (paper: pulse = 0.5 on [0, 5) s) | step[:AMP[:T_ON]]")
    p.add_argument("--disturbance-channels", default=None, help="channels, e.g. '0,1' (default all)")
    p.add_argument("--disturbance-agents", default=None, help="agents, e.g. '0,3' (default all)")
    p.add_argument("--step", type=float, default=None, help="integration step, s (default: chosen from the loop)")
    p.add_argument("--initial", choices=("random", "zero"), default="random",
                   help="initial state: uniform in [-1, 1] from the seed (default) or zero")
    p.add_argument("--record-every", type=int, default=1, help="keep every k-th step in the file (default 1)")
    flags.add_rerun_arguments(p)
    flags.add_exchange_arguments(p)
    g = p.add_argument_group("per-agent scheduling (MATH 9.3)")
    g.add_argument("--rho-mismatch", default=None, metavar="D1,D2,...",
                   help="agent i's plant runs on rho_bar + delta_i, delta_ij uniform in [-Dj, Dj], seeded, piecewise constant")
    g.add_argument("--mismatch-period", type=float, default=None, help="redraw the offsets every this many s (default 1)")
    flags.add_controller_rho_arguments(g)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--progress", action="store_true",
                   help="a progress bar even where stderr is not a terminal (default: only on a terminal)")
    p.set_defaults(func=_simulate)
    return p


def _figures(a: argparse.Namespace) -> int:
    from lpvctrl.app.figures import make_figures
    from lpvctrl.app.flags import check_outputs

    try:
        check_outputs(a, {}, directories=("out",))
        paths = make_figures(a.out, only=a.only, synthesis=not a.no_synthesis)
    except ValueError as exc:
        print(f"lpvctrl figures: error: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(f"wrote {p}")
    return 0


def add_figures_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``figures [--out renders/figures]``."""
    p = subparsers.add_parser("figures", help="the paper's figures 1-6 as PNGs",
                              description="Reproduce the paper's figures (ours beside the published).")
    p.add_argument("--out", default="renders/figures", help="output folder (default renders/figures)")
    p.add_argument("--only", nargs="+", default=None, help="figure ids to make, e.g. 1 3 4 (default all)")
    p.add_argument("--no-synthesis", action="store_true",
                   help="skip our synthesis (figures then show only the published controllers)")
    p.set_defaults(func=_figures)
    return p


def add_parsers(subparsers) -> None:
    """Register ``simulate`` and ``figures`` (the hook :mod:`lpvctrl.app.cli` calls)."""
    add_simulate_parser(subparsers)
    add_figures_parser(subparsers)
