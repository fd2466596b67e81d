"""Benchmark: what each certificate option (MATH §9, whole box) costs in gamma and in time.

For each example plant: synthesise a controller (vertex mode, default options, no certificate),
then certify it by the analysis LMI with each option: the grid of today (4x the synthesis grid),
the whole box, Q = 0 (any delay rate) on both, rate = inf, gamma(dbar) for a few mismatches with
the controllers on their own rho_i and on the common rho_bar, and the largest dbar certified at
twice the nominal whole-box gamma. Also a synthesis with rate = inf on the unicycle's rho1 and
with delay_rate = "any". Prints a table and writes bench/results/certificate.json.

    python bench/bench_certificate.py [--plants unicycle vtol] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

#: these figures time the solvers: no analysis is answered by a stored witness (lpvctrl/lmi/witness.py)
os.environ["LPVCTRL_WITNESS"] = "0"

MISMATCH = {"unicycle": [[0.5, 0.0], [1.0, 0.0], [1.5, 0.0], [2.5, 0.0]], "vtol": [[0.002], [0.01], [0.05]]}
DIRECTION = {"unicycle": [1.0, 0.0], "vtol": [0.01]}


def _timed(fn):
    t = time.perf_counter()
    try:
        out = fn()
    except Exception as exc:  # an infeasible option is a result, not a crash
        return None, time.perf_counter() - t, f"{type(exc).__name__}: {str(exc)[:120]}"
    return out, time.perf_counter() - t, None


def one(name: str, quick: bool) -> dict:
    import numpy as np

    from lpvctrl.lmi.analysis import analyze_controller, certificate_points, largest_mismatch
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.synth.pipeline import synthesize

    plant = load_plant(name)
    t = time.perf_counter()
    res = synthesize(plant, certify_result=False)
    ctrl = res.controller
    rows = {"synthesis": {"gamma_star": res.gamma_star, "gamma_claimed": ctrl.gamma, "seconds": time.perf_counter() - t}}
    pts = certificate_points(plant.box, 2)

    def ana(key, p=plant, **kw):
        r, dt, err = _timed(lambda: analyze_controller(p, ctrl, pts if kw.get("region") == "grid" else None, **kw))
        rows[key] = {"gamma": None if r is None or not r.max_eig < 0 else r.gamma, "seconds": dt, "error": err,
                     "status": None if r is None else r.report.status,
                     "solver": None if r is None else r.report.solver}
        g = rows[key]["gamma"]
        print(f"  {name:9s} {key:34s} gamma {'none' if g is None else f'{g:.4f}':>8s}  {dt:6.1f} s"
              f"{'' if err is None else '  ' + err}", flush=True)
        return r

    ana("grid (today)", region="grid")
    nominal = ana("whole box", region="box")
    ana("grid, Q = 0", region="grid", delay_rate="any")
    ana("whole box, Q = 0", region="box", delay_rate="any")
    inf_box = dataclasses.replace(plant.box, rate=np.where(np.arange(plant.s) == 0, np.inf, plant.box.rate))
    p_inf = dataclasses.replace(plant, box=inf_box)
    ana(f"whole box, rate {plant.params[0]} = inf", p=p_inf, region="box",
        delay_rate="grad" if plant.delay.grad[0] == 0 else "any")
    for mode in ("own", "common"):
        for d in MISMATCH[name][: 2 if quick else None]:
            ana(f"whole box, dbar {d} ({mode})", region="box", mismatch=d, controller_rho=mode)
    if nominal is not None:
        G = 2 * nominal.gamma
        for mode in ("own", "common"):
            tt = time.perf_counter()
            s_, trail = largest_mismatch(plant, ctrl, DIRECTION[name], G, region="box", controller_rho=mode,
                                         rtol=0.05 if quick else 0.01)
            dt = time.perf_counter() - tt
            dmax = [s_ * v for v in DIRECTION[name]]
            rows[f"largest dbar at 2x gamma ({mode})"] = {"at_gamma": G, "dbar": dmax, "seconds": dt, "solves": len(trail)}
            print(f"  {name:9s} largest dbar at gamma {G:.4f} ({mode}): {dmax}  {dt:6.1f} s, {len(trail)} solves",
                  flush=True)
    if name == "unicycle" and not quick:
        for label, p, kw in ((f"synthesis rate {plant.params[0]} = inf", p_inf, {}),
                             ("synthesis delay_rate any", plant, {"delay_rate": "any"})):
            r, dt, err = _timed(lambda: synthesize(p, **kw))
            c = None if r is None else r.certificate
            rows[label] = {"gamma_star": None if r is None else r.gamma_star,
                           "gamma_box": None if c is None else c.gamma_certified,
                           "gamma_grid": None if c is None else c.gamma_grid, "seconds": dt, "error": err}
            print(f"  {name:9s} {label:34s} {rows[label]}", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", nargs="+", default=["unicycle", "vtol"], choices=["unicycle", "vtol"])
    ap.add_argument("--quick", action="store_true", help="fewer mismatch values, a 5 %% bisection, no syntheses")
    ap.add_argument("--out", default="bench/results/certificate.json")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if out.suffix != ".json" or (out.parent.exists() and not out.parent.is_dir()):
        print(f"--out: expected a .json file in a folder, got {str(out)!r}", file=sys.stderr)
        return 2
    from lpvctrl.atomic import write_json_atomic

    results = {"machine": platform.platform(), "python": sys.version.split()[0], "plants": {}}
    for name in args.plants:
        results["plants"][name] = one(name, args.quick)
        write_json_atomic(results, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
