"""argparse wiring for ``lpvctrl simulate`` and ``lpvctrl figures`` (no logic here).

:mod:`lpvctrl.app.cli` calls :func:`add_parsers`, which registers ``simulate`` and ``figures``
on its subparsers; each sets ``func`` to a function of the parsed namespace returning an exit code.
"""

from __future__ import annotations

import argparse
import sys

__all__ = ["add_parsers", "add_simulate_parser", "add_figures_parser"]


def _simulate(a: argparse.Namespace) -> int:
    from lpvctrl.netsim.network import DivergenceError, run_to_file

    try:
        res = run_to_file(
            a.plant, a.controller, a.out, rerun=a.rerun, disturbance=a.disturbance,
            disturbance_channels=a.disturbance_channels, disturbance_agents=a.disturbance_agents,
            duration=a.duration, agents=a.agents, seed=a.seed, switch_period=a.switch_period,
            min_dwell=a.min_dwell, step=a.step, initial=a.initial, record_every=a.record_every,
            progress=not a.quiet)
    except (ValueError, DivergenceError) as exc:
        print(f"lpvctrl simulate: error: {exc}", file=sys.stderr)
        return 2
    m = res.meta
    gain = f"||z||/||w|| = {res.gain:.4g}" if res.w_l2 > 0 else "w = 0"
    rec = f", recording {a.rerun}" if a.rerun else ""
    print(f"wrote {a.out}: N = {m['N']}, {m['n_steps']} steps of {m['step']} s, {gain}{rec}")
    return 0


def add_simulate_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``simulate {unicycle|vtol|PLANT_FILE} --controller FILE.json|published ...``."""
    p = subparsers.add_parser(
        "simulate", help="simulate the N-agent networked closed loop (delay, switching, disturbance)",
        description="Simulate the networked closed loop as a delay differential equation (RK4 with "
                    "cubic Hermite history) and write the run as .npz (arrays time first).")
    p.add_argument("plant", help="unicycle, vtol or a plant file (.toml)")
    p.add_argument("--controller", default="published", help="controller JSON file or 'published' (default)")
    p.add_argument("--agents", type=int, default=None,
                   help="number of agents N (default: the plant family's N; other N use rings sigma = 1..m)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated time, s (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed for switching and random initial state (default 0)")
    p.add_argument("--out", required=True, help="run file RUN.npz")
    p.add_argument("--switch-period", type=float, default=None,
                   help="resampling period of the paper's switching (46)/(52), s (default 0.1 unicycle, 1 vtol)")
    p.add_argument("--min-dwell", type=float, default=None, help="random switching with this minimum dwell time, s")
    p.add_argument("--disturbance", default="none",
                   help="none | pulse[:AMP[:T_ON[:T_OFF]]] (paper: pulse = 0.5 on [0, 5) s) | step[:AMP[:T_ON]]")
    p.add_argument("--disturbance-channels", default=None, help="channels, e.g. '0,1' (default all)")
    p.add_argument("--disturbance-agents", default=None, help="agents, e.g. '0,3' (default all)")
    p.add_argument("--step", type=float, default=None, help="integration step, s (default: chosen from the loop)")
    p.add_argument("--initial", choices=("random", "zero"), default="random",
                   help="initial state: uniform in [-1, 1] from the seed (default) or zero")
    p.add_argument("--record-every", type=int, default=1, help="keep every k-th step in the file (default 1)")
    p.add_argument("--rerun", default=None, help="also write a rerun recording FILE.rrd")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_simulate)
    return p


def _figures(a: argparse.Namespace) -> int:
    from lpvctrl.app.figures import make_figures

    try:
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
