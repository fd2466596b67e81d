"""Render benchmark: frames per second of the videos with and without the plot panel.

    python bench/bench_render.py [--quick] [--size 640x480] [--out bench/results/render.json]

For each robot (unicycle and diffdrive 5 agents, VTOL 4 agents, published gains), the finished trajectory is
rendered frame by frame (:class:`sim.render.FrameMaker`: scene update, edges, trails, overlay,
VTOL decorations) at the 3D view's size, with the panel and without, interleaved, best of 3
(the machine is shared). Reported: fps of each, the panel's own time per frame (copying its pre-drawn
parts, the cursor and the status text), its share of the frame time, and the one-off time to
draw the panel's static parts. Encoding is left out (it is the same with and without the panel
apart from the wider frame). Prints a table and writes the JSON atomically.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: lpvctrl, sim

import lpvctrl  # noqa: E402
from sim.closedloop import load_controller_for, run_scenario  # noqa: E402
from sim.render import FrameMaker, parse_size  # noqa: E402
from sim.robots import get  # noqa: E402
from sim.scenes import build_scene  # noqa: E402

CASES = [("unicycle", 5, 6.0), ("vtol", 4, 6.0), ("diffdrive", 5, 6.0)]


def bench(robot: str, n: int, seconds: float, size, fps: int = 30, repeat: int = 3) -> dict:
    ctrl, plant = load_controller_for(robot, None)
    traj = run_scenario(robot, ctrl, n, seconds, plant=plant)
    frames = int(seconds * fps) + 1
    out = {"robot": robot, "agents": n, "frames": frames, "size": f"{size[0]}x{size[1]}"}
    best = {False: None, True: None}
    for _ in range(repeat):  # interleaved, so that the shared machine's load drifts over both alike
        for panel in (False, True):
            model = build_scene(get(robot), n).model
            t0 = time.perf_counter()
            fm = FrameMaker(traj, model, size=size, panel=panel, controller=ctrl)
            setup = time.perf_counter() - t0
            with fm:
                fm.frame(0.0)  # warm-up: GL context, glyph cache
                fm.timing = {"view_s": 0.0, "panel_s": 0.0, "frames": 0}
                t0 = time.perf_counter()
                for f in range(frames):
                    fm.frame(f / fps)
                wall = time.perf_counter() - t0
            if best[panel] is None or wall < best[panel][0]:
                best[panel] = (wall, dict(fm.timing), setup)
    for panel in (False, True):
        wall, timing, setup = best[panel]
        key = "panel" if panel else "no_panel"
        out[key] = {"fps": frames / wall, "wall_s": wall, "setup_s": setup,
                    "view_ms_per_frame": 1e3 * timing["view_s"] / frames,
                    "panel_ms_per_frame": 1e3 * timing["panel_s"] / frames}
    p = out["panel"]
    out["panel_share_of_frame_time"] = p["panel_ms_per_frame"] / (1e3 * p["wall_s"] / frames)
    out["panel_cost_vs_no_panel"] = out["no_panel"]["fps"] / p["fps"] - 1.0
    # the panel's own time against the 3D view's, both measured inside the same frames
    out["panel_over_view_time"] = p["panel_ms_per_frame"] / p["view_ms_per_frame"]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1.5 s of each run, one repeat")
    ap.add_argument("--size", default="640x480", help="3D view WIDTHxHEIGHT (default 640x480)")
    ap.add_argument("--out", default="bench/results/render.json")
    args = ap.parse_args(argv)
    try:
        size = parse_size(args.size)
    except ValueError as exc:
        print(f"bench_render: error: {exc}", file=sys.stderr)
        return 2
    rows = []
    for robot, n, seconds in CASES:
        r = bench(robot, n, 1.5 if args.quick else seconds, size, repeat=1 if args.quick else 3)
        rows.append(r)
        print(f"{robot:9s} x{n}  {r['size']}: no panel {r['no_panel']['fps']:6.1f} fps, "
              f"panel {r['panel']['fps']:6.1f} fps; panel {r['panel']['panel_ms_per_frame']:.2f} ms/frame "
              f"= {100 * r['panel_share_of_frame_time']:.1f} % of frame time "
              f"(static parts drawn once in {r['panel']['setup_s']:.2f} s)")
    res = {"cases": rows, "gl": os.environ.get("MUJOCO_GL"), "machine": platform.platform(),
           "cpus": os.cpu_count(), "python": platform.python_version(), "lpvctrl": lpvctrl.__version__,
           "note": "frames of a finished trajectory, encoding excluded; best of repeats on a shared machine"}
    lpvctrl.write_json_atomic(res, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
