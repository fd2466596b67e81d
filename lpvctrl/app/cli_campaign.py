"""argparse wiring for ``lpvctrl campaign | campaign-report | campaign-replay | falsify`` (no logic here)."""

from __future__ import annotations

import sys

from lpvctrl.console import progress_option

__all__ = ["add_parsers"]


def _interrupted(what: str, exc: BaseException) -> int:
    from lpvctrl.atomic import stop_exit_code, stop_words

    print(f"lpvctrl {what}: {stop_words(exc)}; results that finished are kept (rerun the same command to resume)",
          file=sys.stderr)
    return stop_exit_code(exc)


def _cmd_campaign(a) -> int:
    from lpvctrl.campaign.runner import run_campaign
    from lpvctrl.campaign.spec import load_spec

    spec = load_spec(a.spec)
    try:
        s = run_campaign(spec, a.out, workers=a.workers, scheduler=a.scheduler, progress=progress_option(a),
                         retry_failed=a.retry_failed, limit=a.limit, batch=a.batch)
    except KeyboardInterrupt as exc:  # also SIGTERM (lpvctrl.atomic.Terminated)
        return _interrupted("campaign", exc)
    st = ", ".join(f"{v} {k}" for k, v in s.get("status", {}).items()) or "nothing to run"
    rate = f", {s['scenarios_per_s']:.3g} scenarios/s" if s.get("completed") else ""
    print(f"wrote {a.out}: {s['scenarios']} scenarios, {s['skipped']} already done, {st} "
          f"in {s['wall_s']:.1f} s{rate}; certified gamma {s['gamma_certified']:.4g}")
    failed = s.get("status", {}).get("failed", 0)
    if s.get("completed") and failed == s["completed"]:
        # nothing ran to the end: not a finished campaign (a memory cap used to fail all and exit 0)
        err = s.get("first_error") or {}
        print(f"lpvctrl campaign: error: all {failed} scenarios run failed; the first (index {err.get('index')}): "
              f"{err.get('error', '?')} (see lpvctrl campaign-report {a.out} --out REPORT)", file=sys.stderr)
        return 1
    return 0


def _cmd_report(a) -> int:
    from lpvctrl.campaign.report import make_report

    paths = make_report(a.results, a.out, worst=a.worst, replay_worst=a.replay_worst)
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_replay(a) -> int:
    from lpvctrl.campaign.report import replay

    r = replay(a.results, a.index, a.out)
    m = r["metrics"]
    print(f"wrote {a.out}: scenario {a.index}, ratio {m.get('ratio', float('nan')):.6g}; "
          f"metrics equal the stored ones: {r['match']}")
    return 0


def _cmd_falsify(a) -> int:
    from lpvctrl.campaign.falsify import falsify

    try:
        res = falsify(a.plant, a.controller, budget=a.budget, out=a.out, workers=a.workers, scheduler=a.scheduler,
                      seed=a.seed, duration=a.duration, progress=progress_option(a), seed_frozen=not a.no_seed,
                      gamma_source=a.gamma, patience=a.patience)
    except KeyboardInterrupt as exc:  # also SIGTERM (lpvctrl.atomic.Terminated)
        from lpvctrl.atomic import stop_exit_code, stop_words

        print(f"lpvctrl falsify: {stop_words(exc)}; nothing written", file=sys.stderr)
        return stop_exit_code(exc)
    print(res["summary"])
    if res["counterexample"]:
        print("!" * 78 + "\nCOUNTEREXAMPLE: gamma_found exceeds gamma_certified beyond the integration error; "
              f"replay kept in {res['replay']}\n" + "!" * 78, file=sys.stderr)
        return 1
    return 0


def add_parsers(sub) -> None:
    """Register the campaign commands on ``sub`` (argparse subparsers)."""
    c = sub.add_parser("campaign", help="run a Monte Carlo campaign (TOML spec) on Dask into a zarr store",
                       description="Run every scenario of a campaign spec as a Dask task (a local cluster of "
                                   "K worker processes, or an existing scheduler) and write the metrics to an "
                                   "xarray Dataset in zarr. Re-running resumes: finished scenarios are skipped.")
    c.add_argument("spec", help="campaign spec (.toml, format lpvctrl-campaign/1)")
    c.add_argument("--out", required=True, help="results store RESULTS.zarr")
    g = c.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="local cluster of K processes, 1 thread each (default: CPUs)")
    g.add_argument("--scheduler", default=None, help="address of a running Dask scheduler, e.g. tcp://10.0.0.1:8786")
    c.add_argument("--retry-failed", action="store_true", help="also rerun scenarios recorded as failed")
    c.add_argument("--limit", type=int, default=None, help="run at most this many pending scenarios (a fraction)")
    c.add_argument("--batch", type=int, default=256,
                   help="results per store write (default 256; also written every 5 s)")
    c.add_argument("--quiet", action="store_true", help="no progress bar")
    c.add_argument("--progress", action="store_true",
                   help="a progress bar even where stderr is not a terminal (default: only on a terminal)")
    c.set_defaults(func=_cmd_campaign)

    r = sub.add_parser("campaign-report", help="histograms against the certified gamma, worst scenarios, summary",
                       description="Report on a campaign's results: ratio histograms against the certified gamma, "
                                   "the worst scenarios with replay commands, failures, summary.md/json.")
    r.add_argument("results", help="results store RESULTS.zarr")
    r.add_argument("--out", required=True, help="report folder")
    r.add_argument("--worst", type=int, default=10, help="how many worst scenarios to list (default 10)")
    r.add_argument("--replay-worst", type=int, default=0, help="also replay the k worst into the folder (default 0)")
    r.set_defaults(func=_cmd_report)

    p = sub.add_parser("campaign-replay", help="rerun one scenario of a campaign and write its run (.npz)",
                       description="Rerun one stored scenario from the spec in the results; the run file is "
                                   "byte-identical on every replay and its metrics equal the stored ones.")
    p.add_argument("results", help="results store RESULTS.zarr")
    p.add_argument("--index", type=int, required=True, help="flat scenario index (see the report)")
    p.add_argument("--out", required=True, help="run file RUN.npz (physics engines also write RUN.mp4)")
    p.set_defaults(func=_cmd_replay)

    f = sub.add_parser("falsify", help="search the admissible signals for the worst ||z||/||w|| (CMA-ES on Dask)",
                       description="Maximise ||z||_2/||w||_2 from zero initial state over rho(t) in the box and "
                                   "rate bound, switching sigma(t) and unit-energy w(t) (multisine/chirp/pulse "
                                   "shapes) with CMA-ES, evaluations spread over Dask workers. Prints gamma_found "
                                   "(a lower bound) beside gamma_certified and the frozen H-inf peak; exits 1 if "
                                   "gamma_found exceeds gamma_certified beyond the integration error.")
    f.add_argument("plant", help="unicycle, vtol or a plant file (.toml)")
    f.add_argument("--controller", default="published", help="controller JSON file or 'published' (default)")
    f.add_argument("--budget", type=int, default=500,
                   help="the most simulations (default 500): whole CMA-ES generations, and two kept for the best "
                        "point at the simulation step and at half of it")
    f.add_argument("--patience", type=int, default=3, metavar="G",
                   help="stop once G generations in a row raise the best ratio by less than 0.1 %% (default 3; "
                        "0: spend the whole budget)")
    f.add_argument("--out", required=True, help="result file F.json (the worst signals' replay beside it, .npz)")
    g = f.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None, help="local cluster of K processes (default: CPUs)")
    g.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")
    f.add_argument("--seed", type=int, default=0, help="seed of the search (default 0)")
    f.add_argument("--duration", type=float, default=None,
                   help="horizon of each simulation, s (default: from the slowest frozen mode)")
    f.add_argument("--no-seed", action="store_true",
                   help="do not start the search at the frozen worst case (frequency, direction, mode)")
    f.add_argument("--gamma", choices=("certify", "controller", "none"), default="certify",
                   help="gamma_certified from lpvctrl's certificate run now (default), from the certificate "
                        "recorded in the controller file, or none")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    f.add_argument("--progress", action="store_true",
                   help="a progress bar even where stderr is not a terminal (default: only on a terminal)")
    f.set_defaults(func=_cmd_falsify)
