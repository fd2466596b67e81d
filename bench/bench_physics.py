"""Physics benchmark: real-time factor of the closed loop and render frames per second.

    python bench/bench_physics.py [--quick] [--out bench/results/physics.json]

Real-time factor = simulated seconds / wall seconds of :func:`sim.closedloop.simulate` (each
robot's scenario from the registry, :func:`sim.closedloop.run_scenario`) with the
published controller and the delay buffer in the loop (physics step 2 ms, control period 10 ms):
5, 30 and 100 unicycles and 4 and 100 VTOLs, best of 3 (the machine is shared). Render fps: frames of a finished trajectory per
wall second at 640x480 (CPU EGL here), including scene update, edges, trails, overlay and
h264 encoding. Prints a table and writes the JSON atomically.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root: lpvctrl, sim

import mujoco  # noqa: E402

import lpvctrl  # noqa: E402
from sim.closedloop import load_controller_for, run_scenario  # noqa: E402
from sim.render import render_trajectory  # noqa: E402
from sim.scenes import build_scene  # noqa: E402

CASES = [("unicycle", 5, 10.0), ("unicycle", 30, 5.0), ("unicycle", 100, 3.0),
         ("vtol", 4, 6.0), ("vtol", 100, 2.0)]


def physics_rtf(robot: str, n: int, seconds: float, repeat: int = 3) -> dict:
    """Best of ``repeat`` runs (the machine is shared: the minimum wall time is the least noisy)."""
    ctrl, plant = load_controller_for(robot, None)
    walls = []
    for _ in range(repeat):
        traj = run_scenario(robot, ctrl, n, seconds, plant=plant)
        walls.append(traj.wall_s)
    best = min(walls)
    return {"robot": robot, "agents": n, "sim_seconds": seconds, "loop_wall_s": best,
            "loop_wall_s_all": walls, "realtime_factor": seconds / best,
            "physics_steps_per_s": seconds / traj.physics_dt / best}


def render_fps(robot: str, n: int, seconds: float, size=(640, 480), repeat: int = 2) -> dict:
    ctrl, plant = load_controller_for(robot, None)
    traj = run_scenario(robot, ctrl, n, seconds, plant=plant)
    model = build_scene(robot, n).model
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.mp4"
        for _ in range(repeat):
            t0 = time.perf_counter()
            render_trajectory(traj, model, out, size=size, fps=30, progress=False)
            walls.append(time.perf_counter() - t0)
    wall = min(walls)
    frames = int(seconds * 30) + 1
    return {"robot": robot, "agents": n, "size": f"{size[0]}x{size[1]}", "frames": frames,
            "wall_s": wall, "fps": frames / wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python bench/bench_physics.py", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "physics.json"))
    args = ap.parse_args(argv)
    if Path(args.out).suffix != ".json":
        ap.error(f"--out: expected a .json file name, got {args.out!r}")
    scale = 0.3 if args.quick else 1.0
    rows = []
    print(f"{'robot':>9} {'N':>4} {'sim s':>6} {'wall s':>7} {'RTF':>7}")
    for robot, n, secs in CASES:
        r = physics_rtf(robot, n, round(secs * scale, 2))
        rows.append(r)
        print(f"{robot:>9} {n:>4} {r['sim_seconds']:>6.1f} {r['loop_wall_s']:>7.2f} {r['realtime_factor']:>7.2f}")
    renders = []
    render_fps("unicycle", 2, 0.5, repeat=1)  # warm-up: GL context, matplotlib glyphs, ffmpeg start
    for robot, n in (("unicycle", 5), ("vtol", 4)):
        r = render_fps(robot, n, 2.0 if not args.quick else 1.0)
        renders.append(r)
        print(f"render {robot} x{n} {r['size']}: {r['fps']:.1f} frames/s ({r['frames']} frames, {r['wall_s']:.1f} s)")
    result = {"physics": rows, "render": renders, "mujoco": mujoco.__version__,
              "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                          "processor": platform.processor(), "MUJOCO_GL": os.environ.get("MUJOCO_GL")},
              "quick": args.quick}
    lpvctrl.write_json_atomic(result, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
