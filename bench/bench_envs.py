"""Environment benchmark: steps per second of the consensus env (sim.envs.consensus_v0), no rendering.

    python bench/bench_envs.py [--quick] [--robot unicycle] [--agents 5 100] [--steps 300]
                               [--out bench/results/envs.json]

For each N: ``env.step`` per wall second with the zero policy (the env alone: physics, exchange,
envelope monitor, observations, rewards, infos), the same with the certified policy (policy time
counted apart: N per-agent controllers in Python), and for reference the bare closed loop
(:func:`sim.closedloop.run_scenario`, the vectorised certified controller, no env) in control
periods per wall second. One control period = one env step = 10 ms of simulated time (5 physics
steps of 2 ms). Best of ``--repeat`` (the machine is shared: the minimum is the least noisy).
Then every baseline policy of ``python -m sim.envs.evaluate`` on the robot's default team (6 s,
seeds 0, 1, 2; the means go to ``policies``, the table of docs/environments.md). Prints a table and
writes the JSON atomically.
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

import mujoco  # noqa: E402

import lpvctrl  # noqa: E402
from sim.closedloop import run_scenario  # noqa: E402
from sim.envs import consensus_v0  # noqa: E402


def env_rate(env, make_policy, steps: int, repeat: int) -> dict:
    """Best of ``repeat`` episodes of ``steps`` steps: env.step calls and policy calls timed apart."""
    best = None
    for r in range(repeat):
        policy = make_policy(env)
        obs, _ = env.reset(seed=r)
        t_env = t_pol = 0.0
        for _ in range(steps):
            t0 = time.perf_counter()
            act = policy(obs)
            t1 = time.perf_counter()
            obs, *_ = env.step(act)
            t_env += time.perf_counter() - t1
            t_pol += t1 - t0
        if best is None or t_env < best["env_s"]:
            best = {"env_s": t_env, "policy_s": t_pol}
    return {"steps": steps, "env_wall_s": best["env_s"], "env_steps_per_s": steps / best["env_s"],
            "policy_wall_s": best["policy_s"], "policy_steps_per_s": steps / best["policy_s"],
            "steps_per_s_with_policy": steps / (best["env_s"] + best["policy_s"]),
            "realtime_factor_env": steps * env.control_dt / best["env_s"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python bench/bench_envs.py", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="50 steps, one repeat")
    ap.add_argument("--robot", default="unicycle", help="a registered robot (default unicycle)")
    ap.add_argument("--agents", type=int, nargs="+", default=[5, 100], help="team sizes (default 5 100)")
    ap.add_argument("--steps", type=int, default=300, help="steps per episode (default 300 = 3 s)")
    ap.add_argument("--repeat", type=int, default=3, help="episodes per case, best taken (default 3)")
    ap.add_argument("--controller", default=None, help="controller (default: the robot's physical one)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "envs.json"))
    args = ap.parse_args(argv)
    if Path(args.out).suffix != ".json":
        ap.error(f"--out: expected a .json file name, got {args.out!r}")
    if any(n < 2 for n in args.agents):
        ap.error(f"--agents: expected team sizes of at least 2, got {args.agents}")
    steps, repeat = (50, 1) if args.quick else (args.steps, args.repeat)
    if steps < 1 or repeat < 1:
        ap.error(f"--steps/--repeat: expected positive counts, got {steps}, {repeat}")
    rows = []
    print(f"{'robot':>9} {'N':>4} {'env steps/s':>12} {'+certified':>11} {'policy/s':>9} {'loop/s':>8} {'build s':>8}")
    for n in args.agents:
        t0 = time.perf_counter()
        env = consensus_v0.parallel_env(args.robot, n, seconds=steps * 0.01, controller=args.controller)
        build = time.perf_counter() - t0
        zero = env_rate(env, consensus_v0.zero_policy, steps, repeat)
        cert = env_rate(env, consensus_v0.certified_policy, steps, repeat)
        walls = [run_scenario(args.robot, env.controller, n, steps * 0.01, rng=r, plant=env.plant).wall_s
                 for r in range(repeat)]
        loop = steps / min(walls)
        rows.append({"robot": args.robot, "agents": n, "build_s": build, "zero_policy": zero, "certified_policy": cert,
                     "closedloop_periods_per_s": loop, "closedloop_wall_s_all": walls})
        print(f"{args.robot:>9} {n:>4} {zero['env_steps_per_s']:>12.0f} {cert['steps_per_s_with_policy']:>11.0f} "
              f"{cert['policy_steps_per_s']:>9.0f} {loop:>8.0f} {build:>8.2f}")
    # the policies' table of docs/environments.md: every baseline on the robot's default team, 6 s (the
    # push at 4 s), seeds 0, 1, 2, as `python -m sim.envs.evaluate ROBOT --seconds 6 --seeds 0 1 2` (means)
    from sim.envs.evaluate import BASELINES, evaluate

    seconds, seeds = (1.0, [0]) if args.quick else (6.0, [0, 1, 2])
    runs = evaluate(list(BASELINES), robot=args.robot, seeds=seeds, seconds=seconds, controller=args.controller)
    keys = ("final_consensus_error", "reduction", "envelope_fraction", "effort", "mean_return")
    policies = [{"policy": name, "robot": args.robot, "seeds": seeds, "seconds": seconds, "agents": rs[0]["n_agents"],
                 "envelope_inside_runs": sum(bool(r["envelope_inside"]) for r in rs),
                 "diverged_runs": sum(bool(r["diverged"]) for r in rs),
                 **{k: float(sum(float(r[k]) for r in rs) / len(rs)) for k in keys}}
                for name in BASELINES for rs in [[r for r in runs if r["policy"] == name]]]
    for p in policies:
        print(f"{p['policy']:>12}: final consensus error {p['final_consensus_error']:.4g}, effort {p['effort']:.4g}")
    result = {"envs": rows, "policies": policies, "steps": steps, "repeat": repeat, "control_dt": 0.01,
              "mujoco": mujoco.__version__,
              "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                          "processor": platform.processor(), "loadavg": list(os.getloadavg())},
              "quick": args.quick}
    lpvctrl.write_json_atomic(result, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
