"""What each design option for the physical runs costs in gamma (issue 9, MATH §9).

For each robot, the first-round controller (the paper's plant file, synthesised in vertex mode)
and the physical controller (``<robot>_physical.toml``, synthesised for any delay rate) are
analysed with the options a physics run needs: the sampled exchange (any delay rate, Q = 0,
MATH §9.1) and per-agent scheduling mismatch (MATH §9.3, controllers on their own rho_i or on the
common rho_bar). Every gamma is the analysis LMI's for that controller and option set, on a
grid of ``--points`` per axis (the cheap cross-check; the shipped certificates are whole-box).
Prints a table and writes bench/results/physics_design.json.

    python bench/bench_physics_design.py [--points 3] [--robots unicycle,vtol] [--cache renders/cache]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

CASES = {
    "unicycle": [
        ("unicycle", "first round (paper plant, box +-5, rate 5)", [
            ("as designed", {}),
            ("any delay rate", {"delay_rate": "any"}),
            *[(f"mismatch plant only {d}", {"mismatch": [d, 0.0], "controller_rho": "common"})
              for d in (0.5, 1.0, 2.0, 2.7)],
            *[(f"mismatch plant only {d}, any delay rate", {"mismatch": [d, 0.0], "controller_rho": "common",
                                                             "delay_rate": "any"}) for d in (1.0, 2.7)],
            *[(f"mismatch controller too {d}", {"mismatch": [d, 0.0], "controller_rho": "own"}) for d in (0.5, 1.0)],
        ]),
        ("unicycle_physical", "physical (slot frame, Omega in [0, 1])", [
            ("any delay rate (as designed)", {"delay_rate": "any"}),
        ]),
    ],
    "vtol": [
        ("vtol", "first round (paper plant, box [0, 1])", [
            ("as designed", {}),
            ("any delay rate", {"delay_rate": "any"}),
            ("mismatch controller too 0.01", {"mismatch": [0.01], "controller_rho": "own"}),
            ("mismatch plant only 0.01", {"mismatch": [0.01], "controller_rho": "common"}),
        ]),
        ("vtol_physical", "physical (cruise box [0.60, 0.76])", [
            ("any delay rate (as designed)", {"delay_rate": "any"}),
            *[(f"mismatch plant only {d}, any delay rate", {"mismatch": [d], "controller_rho": "common",
                                                             "delay_rate": "any"})
              for d in (0.01, 0.02, 0.03, 0.05, 0.08)],
        ]),
    ],
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=3, help="grid points per axis of the analysis (default 3)")
    ap.add_argument("--robots", default="unicycle,vtol")
    ap.add_argument("--cache", default="renders/cache", help="the synthesis cache (default renders/cache)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "physics_design.json"))
    args = ap.parse_args(argv)
    import lpvctrl
    from lpvctrl.lmi.analysis import analyze_controller
    from lpvctrl.lmi.solvers import Infeasible, SolverFailed

    robots = [r.strip() for r in args.robots.split(",") if r.strip()]
    for r in robots:
        if r not in CASES:
            ap.error(f"--robots: expected names from {sorted(CASES)}, got {r!r}")
    rows = []
    for robot in robots:
        for plant_name, label, options in CASES[robot]:
            plant = lpvctrl.load_plant(plant_name)
            syn = {"mode": "vertex"}
            if plant_name.endswith("_physical"):
                syn["delay_rate"] = "any"
            ctrl, _, _ = lpvctrl.cached_synthesis(plant_name, args.cache, **syn)
            pts = plant.box.grid(args.points)
            base = None
            for name, opts in options:
                t = time.perf_counter()
                try:
                    res = analyze_controller(plant, ctrl, pts, **opts)
                    g = float(res.gamma) if getattr(res, "max_eig", -1.0) < 0 else None
                except (Infeasible, SolverFailed):
                    g = None
                base = g if base is None else base
                row = {"robot": robot, "plant": plant_name, "controller": label, "option": name, "options": opts,
                       "gamma": g, "synthesis_gamma": ctrl.gamma,
                       "certified_gamma_whole_box": ctrl.info.get("certificate", {}).get("gamma_certified"),
                       "seconds": time.perf_counter() - t}
                rows.append(row)
                gtxt = f"{g:.4f}" if g is not None else "none found"
                print(f"{plant_name:18s} {name:48s} gamma {gtxt:>10s}  ({row['seconds']:.0f} s)", flush=True)
    # the controllers' own 10 ms sample-and-hold, covered as a second delay on the whole box
    # (lpvctrl.certify.hold_certificate) for the controllers designed without it
    from lpvctrl.certify import hold_certificate

    holds = []
    for robot in robots:
        name = f"{robot}_physical"
        ctrl, _, _ = lpvctrl.cached_synthesis(name, args.cache, mode="vertex", delay_rate="any")
        t = time.perf_counter()
        c = hold_certificate(lpvctrl.load_plant(name), ctrl, 0.01)
        h = {"plant": name, "gamma": c.gamma_certified, "gamma_no_hold": ctrl.gamma, "hold_s": 0.01,
             "region": "whole box", "seconds": time.perf_counter() - t}
        holds.append(h)
        gtxt = "none" if h["gamma"] is None else f"{h['gamma']:.4f}"
        print(f"{name:18s} controller hold 10 ms as a second delay: gamma {gtxt} "
              f"(without: {h['gamma_no_hold']:.4f}), whole box", flush=True)
    out = Path(args.out)
    lpvctrl.write_json_atomic({"points_per_axis": args.points, "machine": platform.platform(), "rows": rows,
                               "controller_hold": holds}, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
