"""Physics benchmark: real-time factor of the closed loop and render frames per second.

    python bench/bench_physics.py [--quick] [--no-video] [--out bench/results/physics.json]

Scene build: seconds of :func:`sim.scenes.build_scene` for the N robots (not in the loop).
Real-time factor = simulated seconds / seconds of :func:`sim.loop.simulate`'s loop (each
robot's scenario from the registry, :func:`sim.closedloop.run_scenario`, the envelope monitor
and the default sampled exchange on), both wall seconds and this process's CPU seconds (on a
shared machine the CPU figure is the one that compares). Unicycles: their physical, certified
controller (:func:`sim.closedloop.physical_controller`, through the one cache), 5, 30 and 1000 of
them in one MuJoCo model (physics step 2 ms, control period 10 ms); for 1000 the row also shows
what the certificate covers of that formation: the eigenvalue range of its pattern family (the
circulants of :func:`sim.loop.pattern_family`, closed form and numerically) inside the
certified lambda range, and whether the run stayed inside the envelope. VTOLs: the published
gains (4 and 100). Best of 3 (1 for 1000 agents; the machine is shared). Render fps: frames
of a finished trajectory per wall second at 640x480 (CPU EGL here), including scene update,
edges, trails, overlay and h264 encoding. Unless ``--no-video``, the 1000-unicycle run's first
10 s (3 s with ``--quick``) is rendered to ``renders/unicycle_1000.mp4`` (640x360 at 15 frames/s and the panel,
the certificate line as in the other videos). Prints a table and writes the JSON atomically.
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

#: (robot, agents, simulated seconds, controller: "physical" (certified) or "published")
CASES = [("unicycle", 5, 10.0, "physical"), ("unicycle", 30, 5.0, "physical"),
         ("unicycle", 1000, 10.0, "physical"), ("vtol", 4, 6.0, "published"), ("vtol", 100, 2.0, "published")]
VIDEO = Path(__file__).resolve().parents[1] / "renders" / "unicycle_1000.mp4"
#: frames per second of that video (a CPU rasteriser draws the 2000 far-view geoms of 1000 robots at about two frames a second)
VIDEO_FPS = 15


def _controller(robot: str, which: str):
    from sim.closedloop import physical_controller

    return physical_controller(robot) if which == "physical" else load_controller_for(robot, None)


def family_coverage(traj, coverage: dict) -> dict:
    """The run's pattern family against the certificate: every eigenvalue of every pattern in the
    certified lambda range (numerically, eigvalsh, and for circulants in closed form)."""
    import numpy as np

    from lpvctrl.model.patterns import circulant_eigenvalues

    lo, hi = (float(x) for x in coverage["lam_range"])
    eig = np.concatenate([np.linalg.eigvalsh(P) for P in traj.patterns])
    N = traj.n_agents
    closed = None
    fam = np.stack([lpvctrl.circulant(N, s) for s in range(1, traj.patterns.shape[0] + 1)]) if N > 4 else None
    if fam is not None and fam.shape == traj.patterns.shape and np.array_equal(fam, traj.patterns):
        ce = np.concatenate([circulant_eigenvalues(N, s) for s in range(1, fam.shape[0] + 1)])
        closed = [float(ce.min()), float(ce.max())]
    tol = 1e-9
    return {"patterns": int(traj.patterns.shape[0]), "agents": N,
            "eigenvalues": [float(eig.min()), float(eig.max())], "eigenvalues_closed_form": closed,
            "certified_lam_range": [lo, hi],
            "inside": bool(eig.min() >= lo - tol and eig.max() <= hi + tol)}


def physics_rtf(robot: str, n: int, seconds: float, which: str = "published", repeat: int = 3,
                keep: bool = False):
    """Best of ``repeat`` runs (the machine is shared: the minimum is the least noisy); with
    ``keep`` also the last trajectory and the controller."""
    from sim.closedloop import run_label

    from sim.robots import get
    from sim.scenes import build_scene

    ctrl, plant = _controller(robot, which)
    t0 = time.perf_counter()
    build_scene(get(robot), n)  # the N-robot scene alone (each run below builds its own)
    scene_s = time.perf_counter() - t0
    walls, cpus = [], []
    for _ in range(repeat):
        traj = run_scenario(robot, ctrl, n, seconds, plant=plant)
        walls.append(traj.wall_s)
        cpus.append(traj.cpu_s)
    best, best_cpu = min(walls), min(cpus)
    env = traj.envelope
    row = {"robot": robot, "agents": n, "controller": which, "label": run_label(robot, ctrl, plant),
           "sim_seconds": seconds, "scene_build_s": scene_s, "loop_wall_s": best, "loop_wall_s_all": walls, "loop_cpu_s": best_cpu,
           "loop_cpu_s_all": cpus, "realtime_factor": seconds / best, "realtime_factor_cpu": seconds / best_cpu,
           "physics_steps_per_s": seconds / traj.physics_dt / best,
           "certified_gamma": env.get("certificate", {}).get("gamma"),
           "envelope_inside": env.get("inside"), "envelope_left": env.get("left"),
           "load_average": list(os.getloadavg())}
    if n > 100:
        row["family"] = family_coverage(traj, env["certificate"])
    return (row, traj, ctrl, plant) if keep else row


def render_fps(robot: str, n: int, seconds: float, size=(640, 480), repeat: int = 2) -> dict:
    ctrl, plant = load_controller_for(robot, None)
    traj = run_scenario(robot, ctrl, n, seconds, plant=plant)
    model = traj.scene.model  # the scene the run was compiled on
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
    ap.add_argument("--quick", action="store_true", help="shorter runs (0.3 of the durations, one repeat)")
    ap.add_argument("--no-video", action="store_true", help="do not render renders/unicycle_1000.mp4")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "physics.json"))
    args = ap.parse_args(argv)
    if Path(args.out).suffix != ".json":
        ap.error(f"--out: expected a .json file name, got {args.out!r}")
    if not args.no_video:
        from sim._cli import check_output

        check_output(str(VIDEO), ".mp4", "--video")
    scale = 0.3 if args.quick else 1.0
    rows = []
    print(f"{'robot':>9} {'N':>5} {'ctrl':>9} {'scene s':>7} {'sim s':>6} {'wall s':>7} {'RTF':>7} {'cpu s':>7} {'RTF cpu':>8} envelope")
    for robot, n, secs, which in CASES:
        big = n > 100
        out = physics_rtf(robot, n, round(secs * scale, 2), which, repeat=1 if (args.quick or big) else 3,
                          keep=(robot == "unicycle" and big))
        r = out[0] if isinstance(out, tuple) else out
        rows.append(r)
        print(f"{robot:>9} {n:>5} {which:>9} {r['scene_build_s']:>7.2f} {r['sim_seconds']:>6.1f} {r['loop_wall_s']:>7.2f} "
              f"{r['realtime_factor']:>7.2f} {r['loop_cpu_s']:>7.2f} {r['realtime_factor_cpu']:>8.2f} "
              f"{'inside' if r['envelope_inside'] else 'LEFT ' + ', '.join(r['envelope_left'] or [])}", flush=True)
        if "family" in r:
            f = r["family"]
            print(f"{'':>9} patterns of {n} agents: eigenvalues [{f['eigenvalues'][0]:.4g}, {f['eigenvalues'][1]:.4g}] "
                  f"in the certified range {f['certified_lam_range']}: {f['inside']}")
        if isinstance(out, tuple) and not args.no_video:
            _, traj, ctrl, plant = out
            t0 = time.perf_counter()
            render_trajectory(traj, traj.scene.model, VIDEO, size=(640, 360), fps=VIDEO_FPS, progress=False,
                              controller=ctrl, plant=plant)
            r["video"] = {"path": "renders/unicycle_1000.mp4", "size": "640x360", "fps": VIDEO_FPS,
                          "seconds": float(traj.t[-1]),
                          "render_wall_s": time.perf_counter() - t0, "bytes": VIDEO.stat().st_size}
            print(f"wrote {VIDEO} ({VIDEO.stat().st_size / 1e6:.1f} MB, {r['video']['render_wall_s']:.0f} s)", flush=True)
    renders = []
    render_fps("unicycle", 2, 0.5, repeat=1)  # warm-up: GL context, matplotlib glyphs, ffmpeg start
    for robot, n in (("unicycle", 5), ("vtol", 4)):
        r = render_fps(robot, n, 2.0 if not args.quick else 1.0)
        renders.append(r)
        print(f"render {robot} x{n} {r['size']}: {r['fps']:.1f} frames/s ({r['frames']} frames, {r['wall_s']:.1f} s)")
    result = {"physics": rows, "render": renders, "mujoco": mujoco.__version__,
              "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                          "processor": platform.processor(), "MUJOCO_GL": os.environ.get("MUJOCO_GL")},
              "quick": args.quick, "load_average": list(os.getloadavg())}
    lpvctrl.write_json_atomic(result, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
