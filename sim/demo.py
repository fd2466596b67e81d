"""The main job: synthesis, fidelity, physics closed loops, videos and figures, each stage timed.

``python -m sim.demo [--quick] [--no-synthesis] [--no-videos] [--no-figures] [--out renders]``

1. synthesis + certificate of both examples (``lpvctrl.cached_synthesis``: cached under
   ``renders/cache/`` by a hash of the plant file, the options and the library version; a stale
   or corrupt entry is re-done) and the certificate of the published gains: a table of gamma,
   time and certificate; the controllers are written to ``renders/controllers/``;
2. fidelity reports of both robots (``renders/fidelity_*.json``, ``.png``);
3. physics closed loops with the synthesised controllers: 5 unicycles orbiting the obstacle
   (push), 4 VTOLs (gust), 30 unicycles; consensus-error summaries and the comparison with the
   network simulation (``renders/closedloop_*.json``, ``renders/compare_*.png``);
4. videos ``renders/unicycle_orbit.mp4`` and ``renders/vtol_gust.mp4``;
5. the paper's figures under ``renders/figures/`` (our controllers from the same cache).
Prints the wall time of each stage and writes ``renders/demo_times.json``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import lpvctrl

__all__ = ["main"]

class _Stages:
    def __init__(self):
        self.times: dict[str, float] = {}

    def run(self, name: str, fn):
        t0 = time.perf_counter()
        print(f"[{name}] ...", flush=True)
        out = fn()
        dt = time.perf_counter() - t0
        self.times[name] = dt
        print(f"[{name}] done in {dt:.1f} s", flush=True)
        return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="renders", help="output folder (default renders)")
    ap.add_argument("--quick", action="store_true", help="short horizons and coarse fidelity grids")
    ap.add_argument("--no-synthesis", action="store_true", help="use the published gains")
    ap.add_argument("--no-videos", action="store_true")
    ap.add_argument("--no-figures", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    st = _Stages()
    wall0 = time.perf_counter()

    from . import compare, fidelity
    from .closedloop import consensus_summary, load_controller_for, unicycle_orbit, vtol_gust

    ctrl_files: dict[str, Path | None] = {"unicycle": None, "vtol": None}
    if not args.no_synthesis:
        def synth():
            table, paths = lpvctrl.examples_table(out / "controllers", cache_dir=out / "cache", progress=False)
            print("  " + table.replace("\n", "\n  "))
            ctrl_files.update(paths)
        st.run("synthesis", synth)

    def fid():
        for robot in ("unicycle", "vtol"):
            fidelity.main([robot, "--out", str(out / f"fidelity_{robot}.json"),
                           "--plot", str(out / f"fidelity_{robot}.png")] + (["--quick"] if args.quick else []))
    st.run("fidelity", fid)

    def physics():
        scale = 0.5 if args.quick else 1.0
        cases = [("unicycle", 5, 12.0), ("vtol", 4, 20.0), ("unicycle", 30, 12.0)]
        for robot, n, secs in cases:
            ctrl, _ = load_controller_for(robot, ctrl_files[robot])
            if robot == "unicycle":
                traj = unicycle_orbit(ctrl, n, secs * scale)
                summ = consensus_summary(traj, traj.events["push_window"][0])
            else:
                traj = vtol_gust(ctrl, n, secs * scale)
                summ = consensus_summary(traj, traj.events["gust_window"][0])
            lpvctrl.write_json_atomic(summ, out / f"closedloop_{robot}_{n}.json")
            print(f"  {robot} x{n}: consensus error {summ['initial']:.3g} -> peak "
                  f"{summ['peak_after_disturbance']:.3g} at {summ['t_peak']:.2f} s -> "
                  f"{summ['final']:.3g} at {summ['seconds']:.0f} s (real time x{summ['realtime_factor']:.1f})")
        for robot in ("unicycle", "vtol"):
            compare.main([robot, "--out", str(out / f"compare_{robot}.json"),
                          "--plot", str(out / f"compare_{robot}.png")]
                         + (["--seconds", "5"] if args.quick else [])
                         + (["--controller", str(ctrl_files[robot])] if ctrl_files[robot] else []))
    st.run("physics", physics)

    if not args.no_videos:
        def videos():
            from .render import render

            secs = {"unicycle": 4.0 if args.quick else None, "vtol": 4.0 if args.quick else None}
            for robot, name in (("unicycle", "unicycle_orbit"), ("vtol", "vtol_gust")):
                p = render(robot, ctrl_files[robot], out / f"{name}.mp4", seconds=secs[robot], progress=True)
                print(f"  wrote {p}")
        st.run("videos", videos)

    if not args.no_figures:
        def figures():
            paths = lpvctrl.make_figures(out / "figures", synthesis=not args.no_synthesis, cache_dir=out / "cache")
            print("  wrote " + ", ".join(str(p) for p in paths))
        st.run("figures", figures)

    total = time.perf_counter() - wall0
    print("\nstage times:")
    for k, v in st.times.items():
        print(f"  {k:<10} {v:7.1f} s")
    print(f"  {'total':<10} {total:7.1f} s")
    lpvctrl.write_json_atomic({"stages_s": st.times, "total_s": total, "quick": args.quick},
                               out / "demo_times.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
