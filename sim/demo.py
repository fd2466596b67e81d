"""The main job: synthesis, fidelity, physics closed loops, videos and figures, each stage timed.

``python -m sim.demo [--quick] [--no-synthesis] [--no-videos] [--no-figures] [--out renders]
[--robots NAME,NAME] [--workers K]``

0. "ahead": the work of the stages below as jobs on ``--workers`` processes (default 2), the
   longest first, each as soon as what it needs exists: each example's synthesis and its
   published gains' certificate, each robot's fidelity report, each robot's physics runs with
   its physical controller and the video of its first run (one job, so that the video shows that
   run), each robot's comparison with the network simulation (after its controller's job) and the
   paper's figures (after both syntheses). Solver results land in the one cache, files in
   ``--out``; the stages below print what their jobs did and do themselves whatever did not run
   ahead (one worker, or a job that failed there: its stage raises it in full);
1. synthesis + certificate of both examples (``lpvctrl.cached_synthesis``: cached under
   ``renders/cache/`` by a hash of the plant file, the options and the library version; a stale
   or corrupt entry is re-done) and the certificate of the published gains: a table of gamma,
   time and certificate; the controllers are written to ``renders/controllers/``;
2. the fidelity report of every registered robot (``renders/fidelity_*.json``, ``.png``);
3. physics closed loops, each robot's ``demo_cases`` (e.g. 5 unicycles orbiting the obstacle
   (push), 4 VTOLs (gust), 30 unicycles), with the robot's physical controller (its
   ``physical_plant``, synthesised and certified through the same cache) and the sampled
   exchange: these runs are labelled "certified", and each one's envelope monitor must report
   ``inside = true`` (``renders/closedloop_<robot>_<N>.json``); then the robot's stress scenario
   (``Robot.stress``, e.g. a 1000 N push, an 8 m/s gust), labelled "outside the certificate",
   which must leave it (``renders/closedloop_<robot>_stress.json``); a robot without a physical
   plant runs its paper controller, labelled "first round (not certified for the physics)";
   then the comparison with the network simulation (``renders/compare_*.png``);
4. one video per robot (``renders/<robot's video>.mp4``, e.g. ``unicycle_orbit.mp4``) of its first physics
   run of stage 3 (rendered from that trajectory, not simulated again);
5. the paper's figures under ``renders/figures/`` (our controllers from the same cache).
With ``--robots``, only the paper examples those robots run are synthesised (with their published
gains), and the figures, which show both examples, are skipped unless both are run.
Prints the wall time of each stage and writes ``renders/demo_times.json``. Exits 1 if a run
labelled certified leaves its envelope or lists the hold of u or an actuator (servo, lag) under
``not_covered`` (the list is printed and in ``demo_times.json``).
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # entry point: choose the GL backend before MuJoCo loads
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sim._cli import require_gl

    require_gl("python -m sim.demo")  # an unavailable backend: one line and exit 2, not a traceback

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import lpvctrl  # noqa: E402
from lpvctrl.console import fmt  # noqa: E402

from ._cli import entry_point  # noqa: E402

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


#: wall and CPU seconds of each job run ahead in this process's main job (written to demo_times.json)
JOB_TIMES: dict[str, dict] = {}


def _timed_job(*args) -> tuple[float, float, object]:
    """(wall s, CPU s, result) of :func:`_solve_job` in its worker."""
    t, c = time.perf_counter(), time.process_time()
    res = _solve_job(*args)
    return time.perf_counter() - t, time.process_time() - c, res


def _solve_job(kind: str, name: str, cache: str, out: str = "", quick: bool = False):
    """One job of the main job run ahead, in a worker process: a solver job's result lands in the one
    cache (a synthesis entry, or the witnesses of a certificate's analysis LMIs), where the stages
    find it; a fidelity job writes the robot's report and plot into ``out`` (its stage reads them); a
    robot job runs the robot's physics runs and (robot+video) renders its video, writing into
    ``out``, and returns what its stage prints (:func:`_robot_runs` without the trajectory)."""
    from lpvctrl.lmi import witness

    witness.use_folder(Path(cache) / "witness")
    if kind == "fidelity":
        os.environ.setdefault("MUJOCO_GL", "egl")
        from . import fidelity

        o = Path(out)
        fidelity.run(name, o / f"fidelity_{name}.json", o / f"fidelity_{name}.png", quick=quick)
    elif kind == "example":
        lpvctrl.cached_synthesis(name, cache, mode="vertex")
    elif kind == "published":
        from lpvctrl.app.api import certify_controller
        from lpvctrl.paper.published import published_controller

        certify_controller(published_controller(name), name)
    elif kind == "compare":  # name: the robot; its controller exists by now (see _JOB_NEEDS)
        os.environ.setdefault("MUJOCO_GL", "egl")
        return _compare(name, Path(out), Path(cache), quick)
    elif kind == "figures":
        return [str(p) for p in lpvctrl.make_figures(Path(out) / "figures", synthesis=True, cache_dir=cache)]
    elif kind in ("robot", "robot+video"):
        os.environ.setdefault("MUJOCO_GL", "egl")
        from .robots import get

        r = get(name)
        got = _robot_runs(r, Path(out), Path(cache), quick, None)
        traj = got.pop("trajectory")
        if kind == "robot+video":
            got["video"] = str(_render_video(r, got["phys_file"], Path(out), quick, traj, progress=False))
        return got
    return None


#: rough CPU seconds of each job run ahead (a quiet 2-core machine, bench/bench_suite.py's main job
#: at the shipped witnesses: the published gains' certificates are re-checks now), for the order they
#: start in: the longest first, so that the two workers end together; the two syntheses ranked as if
#: they cost 20 s (they take 5-9), so that they start first on the second worker: the comparisons and
#: the figures wait for them
_JOB_COST = {("robot+video", "vtol"): 33.0, ("example", "vtol"): 21.0, ("example", "unicycle"): 20.5,
             ("robot+video", "diffdrive"): 17.0, ("robot+video", "unicycle"): 16.0, ("figures", "paper"): 10.0,
             ("fidelity", "diffdrive"): 9.5, ("fidelity", "unicycle"): 6.5, ("fidelity", "vtol"): 5.0,
             ("published", "vtol"): 1.5, ("published", "unicycle"): 1.5}


def _compare_controller(r, out: Path, cache: Path) -> Path:
    """The controller file a robot's physics-vs-network comparison runs: its physical controller's
    (written by its physics runs) if ``compare_physical``, else its paper example's synthesis from
    the cache, written where the synthesis stage writes it."""
    if r.compare_physical and r.physical_plant:
        return out / "controllers" / f"{r.physical_plant}.json"
    name = r.plants()["paper"].name
    path = out / "controllers" / f"{name}.json"
    ctrl, _, _ = lpvctrl.cached_synthesis(name, cache, mode="vertex")
    ctrl.save(path)
    return path


def _compare(robot: str, out: Path, cache: Path, quick: bool) -> str:
    """A robot's physics-vs-network comparison (``compare_<robot>.json``, ``.png``); its line."""
    from . import compare
    from .robots import get

    r = get(robot)
    rep, png = compare.run(r, out / f"compare_{robot}.json", out / f"compare_{robot}.png",
                           seconds=5.0 if quick else None, controller=_compare_controller(r, out, cache))
    return (f"  {robot}: physics vs network, max |difference| {rep['max_abs_difference']:.3g} "
            f"({rep['max_difference_relative_to_peak']:.2%} of the peak); wrote {png.name}")


def _video_name(r) -> str:
    return f"{r.default('video') or f'{r.name}_demo'}.mp4"


def _render_video(r, controller, out: Path, quick: bool, traj, progress: bool = True) -> Path:
    """The robot's video of ``traj`` (its first physics run), or of a run made for it when None."""
    from .render import render

    return render(r, controller, out / _video_name(r), seconds=4.0 if quick else None, progress=progress,
                  visual_gain=r.default("video_gain"), trajectory=traj)


def _robot_runs(r, out: Path, cache: Path, quick: bool, controller_file) -> dict:
    """The robot's demo cases and its stress scenario (stage 3 without the network comparison):
    the printed lines, the certified runs that left their envelope or list an actuation under
    not_covered, the physical controller's file and the first run's trajectory. controller_file:
    the paper controller for a robot without a physical plant (None: its physical controller)."""
    from .closedloop import (load_controller_for, physical_controller, run_label, run_scenario, summarize,
                             uncovered_actuation)

    lines, failures, phys_file, first = [], [], None, None
    scale = 0.5 if quick else 1.0
    robot = r.name
    if r.physical_plant and controller_file is None:
        ctrl, plant = physical_controller(r, cache_dir=cache)
        phys_file = str(ctrl.save(out / "controllers" / f"{plant.name}.json"))
        label = run_label(r, ctrl, plant)
    else:
        ctrl, plant = load_controller_for(r, controller_file)
        label = "first round (not certified for the physics)"
    for n, secs in r.default("demo_cases"):
        traj = run_scenario(r, ctrl, n, secs * scale, plant=plant)
        first = traj if first is None else first
        summ = dict(summarize(traj, fidelity_dir=out), label=label)
        lpvctrl.write_json_atomic(summ, out / f"closedloop_{robot}_{n}.json")
        env = summ["envelope"]
        verdict = "inside its envelope" if env["inside"] else f"LEFT its envelope ({', '.join(env['left'])})"
        lines.append(f"  {robot} x{n} [{label}, gamma {fmt(env['certificate'].get('gamma'))}]: {verdict}; "
                     f"consensus error {summ['initial']:.3g} -> peak {summ['peak_after_disturbance']:.3g} at "
                     f"{summ['t_peak']:.2f} s -> {summ['final']:.3g} at {summ['seconds']:.0f} s "
                     f"(real time x{summ['realtime_factor']:.1f})")
        if label.startswith("certified") and not env["inside"]:  # also "certified except its actuators"
            failures.append(f"{robot} x{n}: left {env['left']} (first at t = {env['first_exit']:.2f} s)")
        bare = uncovered_actuation(summ["not_covered"]) if label == "certified" else []
        if bare:  # certified must mean covered: the hold and the actuators inside the certificate
            failures.append(f"{robot} x{n}: lists {bare} under not_covered")
    stress = r.stress
    if stress and label.startswith("certified"):
        n = r.default("agents")
        traj = run_scenario(r, ctrl, n, r.default("seconds") * scale, plant=plant, **stress)
        summ = dict(summarize(traj, fidelity_dir=out), label="outside the certificate", stress=stress)
        lpvctrl.write_json_atomic(summ, out / f"closedloop_{robot}_stress.json")
        env = summ["envelope"]
        lines.append(f"  {robot} x{n} [outside the certificate: {stress}]: envelope inside = {env['inside']}"
                     + (f" (left {', '.join(env['left'])}, first at t = {env['first_exit']:.2f} s)" if not env["inside"]
                        else " -- the stress did not leave the envelope"))
    return {"lines": lines, "failures": failures, "phys_file": phys_file, "trajectory": first}


def _solve_ahead(jobs: list[tuple[str, str]], cache: Path, workers: int, out: Path | None = None,
                 quick: bool = False, needs: dict | None = None, run=None) -> dict:
    """Run the jobs (syntheses, certificates, fidelity reports, robot runs, comparisons, figures) on
    ``workers`` processes before the stages that use them, each as soon as the jobs it ``needs``
    ({job: [jobs]}) have succeeded, in the order given otherwise; returns {(kind, name): result} of
    those that succeeded. A job that fails here (or whose prerequisite failed) is left to its stage,
    which raises it in full. run: the worker function (default :func:`_timed_job`; importable, it
    runs in spawned processes)."""
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    needs = needs or {}
    run = run or _timed_job
    done: dict = {}
    waiting = list(jobs)
    ctx = multiprocessing.get_context("spawn")  # clean interpreters: no forked MuJoCo, BLAS or solver state
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futs: dict = {}

        def submit_ready():
            for job in [j for j in waiting if all(n in done for n in needs.get(j, ()))]:
                waiting.remove(job)
                futs[pool.submit(run, job[0], job[1], str(cache), str(out or ""), quick)] = job

        try:
            submit_ready()
            while futs:
                finished, _ = wait(list(futs), return_when=FIRST_COMPLETED)
                for f in finished:
                    kind, name = futs.pop(f)
                    exc = f.exception()
                    if exc is None:
                        wall, cpu, done[(kind, name)] = f.result()
                        JOB_TIMES[f"{kind} {name}"] = {"wall_s": wall, "cpu_s": cpu}
                    what = "solved" if kind in ("example", "published") else "done"
                    what += f" in {wall:.1f} s ({cpu:.1f} s CPU)" if exc is None else ""
                    print(f"  {kind} {name}: " + (what if exc is None else f"left to its stage ({type(exc).__name__}: "
                                                                          f"{str(exc)[:120]})"), flush=True)
                submit_ready()
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return done


def _check_out_folder(ap, args) -> None:
    """--out: a writable folder (or one that can be made), checked before any work."""
    from lpvctrl.app.flags import check_outputs

    try:
        check_outputs(args, {}, directories=("out",))
    except ValueError as exc:
        ap.error(str(exc))


def _fidelity_stage(robot_of: dict, out: Path, ahead: set, quick: bool) -> None:
    """Each robot's fidelity report: read where its job ran ahead in this run, else made here."""
    import json

    from . import fidelity

    for robot, r in robot_of.items():
        js, png = out / f"fidelity_{robot}.json", out / f"fidelity_{robot}.png"
        if ("fidelity", robot) in ahead:  # written by its job ahead, in this run
            rep = json.loads(js.read_text())
        else:
            rep, js, png = fidelity.run(r, js, png, quick=quick)
        print(f"  {robot}: meets target {rep['summary']['meets_target']}; wrote {js.name}, {png.name}")


@entry_point("sim.demo")
def main(argv=None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from . import compare
    from .robots import get, names

    ap = argparse.ArgumentParser(prog="python -m sim.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="renders", help="output folder (default renders)")
    ap.add_argument("--quick", action="store_true", help="short horizons and coarse fidelity grids")
    ap.add_argument("--no-synthesis", action="store_true", help="use the published gains")
    ap.add_argument("--no-videos", action="store_true")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--workers", type=int, default=2,
                    help="processes for the jobs run ahead of the stages (syntheses, certificates, fidelity "
                         "reports, each robot's physics runs and video; default 2; 1: each in its stage)")
    ap.add_argument("--robots", default=None,
                    help=f"comma-separated robots (default all registered: {','.join(names())})")
    args = ap.parse_args(argv)
    robots = names() if args.robots is None else [s.strip() for s in args.robots.split(",") if s.strip()]
    for r in robots:
        if r not in names():
            ap.error(f"--robots: unknown robot {r!r}; expected names from {names()}")
    _check_out_folder(ap, args)
    robot_of = {name: get(name) for name in robots}  # each name resolved once: the stages get the Robot
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    from lpvctrl.lmi import witness

    witness.use_folder(out / "cache" / "witness")  # beside the synthesis cache the stages share
    if not 1 <= args.workers <= 64:
        ap.error(f"--workers: expected 1 to 64 processes, got {args.workers}")
    st = _Stages()
    wall0 = time.perf_counter()

    ctrl_files: dict[str, Path] = {}  # plant name -> controller file (absent: published gains)
    # the paper examples the chosen robots run: only those are synthesised (all robots: both)
    from lpvctrl.model.plantfile import EXAMPLES

    all_paper_plants = {n for n in EXAMPLES if not n.endswith("_physical")}
    paper_plants = {robot_of[r].plants()["paper"].name for r in robots} & all_paper_plants

    # the solver jobs are independent: run them ahead on --workers processes, most expensive first
    jobs = [] if args.no_synthesis else [(kind, p) for p in sorted(paper_plants) for kind in ("published", "example")]
    jobs += [("fidelity", r) for r in robots]  # independent of every solve: beside them, not after
    robot_kind = "robot" if args.no_videos else "robot+video"
    if not args.no_synthesis:  # each robot's physics runs (and video) with its physical controller
        jobs += [(robot_kind, r) for r in robots if robot_of[r].physical_plant]
    needs: dict = {}
    if not args.no_synthesis:  # the comparisons and the figures need controllers: they follow their jobs
        for r in robots:
            rb = robot_of[r]
            if rb.compare_physical and rb.physical_plant:
                needs[("compare", r)] = [(robot_kind, r)]
            elif rb.plants()["paper"].name in paper_plants:
                needs[("compare", r)] = [("example", rb.plants()["paper"].name)]
        if not args.no_figures and paper_plants == all_paper_plants:
            needs[("figures", "paper")] = [("example", p) for p in sorted(paper_plants)]
        jobs += [j for j, pre in needs.items() if pre]
    jobs.sort(key=lambda j: -_JOB_COST.get(j, 1.0))  # the longest first: two workers end together
    ahead_results: dict = {}
    if args.workers > 1 and len(jobs) > 1:
        ahead_results = st.run("ahead", lambda: _solve_ahead(jobs, out / "cache", args.workers, out, args.quick,
                                                             needs))
    ahead = set(ahead_results)
    if not args.no_synthesis:
        def synth():
            table, paths = lpvctrl.examples_table(out / "controllers", cache_dir=out / "cache", progress=False,
                                                  names=sorted(paper_plants))
            print("  " + table.replace("\n", "\n  "))
            ctrl_files.update(paths)
        st.run("synthesis", synth)

    def controller_file(robot):
        return ctrl_files.get(robot_of[robot].plants()["paper"].name)

    st.run("fidelity", lambda: _fidelity_stage(robot_of, out, ahead, args.quick))

    failures: list[str] = []  # certified runs that left their envelope
    phys_files: dict[str, Path] = {}  # robot -> physical controller file (for the videos)
    video_runs: dict = {}  # robot -> its first demo case's trajectory: the video shows that run, not a re-run
    videos_done: set[str] = set()  # robots whose video was rendered by their job ahead

    def physics():
        for robot in robots:
            got = ahead_results.get((robot_kind, robot))
            if got is None:  # not run ahead (one worker, no physical plant, or its job failed): here
                cf = None if (robot_of[robot].physical_plant and not args.no_synthesis) else controller_file(robot)
                got = _robot_runs(robot_of[robot], out, out / "cache", args.quick, cf)
                video_runs[robot] = got.pop("trajectory")
            elif got.get("video"):
                videos_done.add(robot)
            print("\n".join(got["lines"]))
            failures.extend(got["failures"])
            if got["phys_file"]:
                phys_files[robot] = Path(got["phys_file"])
        for robot in robots:
            if ("compare", robot) in ahead_results:
                print(ahead_results[("compare", robot)])
                continue
            # a robot whose network twin runs on its physical plant compares its physical controller
            cf = (phys_files.get(robot) if robot_of[robot].compare_physical else None) \
                or controller_file(robot)
            rep, png = compare.run(robot_of[robot], out / f"compare_{robot}.json", out / f"compare_{robot}.png",
                                   seconds=5.0 if args.quick else None, controller=cf)
            print(f"  {robot}: physics vs network, max |difference| {rep['max_abs_difference']:.3g} "
                  f"({rep['max_difference_relative_to_peak']:.2%} of the peak); wrote {png.name}")
    st.run("physics", physics)

    if not args.no_videos:
        def videos():
            for robot in robots:
                if robot in videos_done:
                    print(f"  wrote {out / _video_name(robot_of[robot])} (rendered ahead from its first physics run)")
                    continue
                p = _render_video(robot_of[robot], phys_files.get(robot) or controller_file(robot), out, args.quick,
                                  video_runs.get(robot))
                print(f"  wrote {p}")
        st.run("videos", videos)

    if not args.no_figures and not args.no_synthesis and paper_plants != all_paper_plants:
        print(f"[figures] skipped: the paper's figures show both examples; these robots run {sorted(paper_plants)} "
              "(run without --robots, or with --no-synthesis)")
    elif not args.no_figures:
        def figures():
            paths = ahead_results.get(("figures", "paper")) or \
                lpvctrl.make_figures(out / "figures", synthesis=not args.no_synthesis, cache_dir=out / "cache")
            print("  wrote " + ", ".join(str(p) for p in paths))
        st.run("figures", figures)

    total = time.perf_counter() - wall0
    print("\nstage times:")
    for k, v in st.times.items():
        print(f"  {k:<10} {v:7.1f} s")
    print(f"  {'total':<10} {total:7.1f} s")
    lpvctrl.write_json_atomic({"stages_s": st.times, "total_s": total, "quick": args.quick, "ahead_jobs": JOB_TIMES,
                               "robots": robots, "certified_runs_outside": failures}, out / "demo_times.json")
    if failures:
        print("\nruns labelled certified that left their envelope:\n  " + "\n  ".join(failures), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
