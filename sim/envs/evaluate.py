"""Evaluate policies on the consensus environment over seeds: a table and a plot.

``python -m sim.envs.evaluate ROBOT [--agents N] [--seconds T] [--seeds 0 1 2]
[--policy certified zero local_lqg proportional MODULE:FACTORY ...] [--out TABLE.csv] [--json RUNS.json]
[--plot FIGURE.png] [exchange and disturbance flags]``

Each policy runs one episode per seed in :func:`sim.envs.consensus_v0.parallel_env` (the same
env, the same seeds, so every policy meets the same initial states, graphs and rounds). Per run:

    final_consensus_error   sqrt(mean_i |x_i|^2) at the last tick (sim.metrics.consensus_error)
    peak_consensus_error    its largest value over the run (the start, or the disturbance's)
    reduction               peak / final: how far it came down from its worst
    envelope_fraction       fraction of the control periods inside what the certified
                            controller's certificate covers (sim.envelope); envelope_inside: all
    effort                  mean over the steps of mean_i |u_i|^2
    mean_return             the agents' mean summed reward

``certified`` is :func:`~sim.envs.consensus_v0.certified_policy`, ``zero`` every command 0,
``local_lqg`` each agent's own discrete-time LQG ignoring its neighbours
(:func:`~sim.envs.consensus_v0.local_lqg_policy`), ``proportional`` each agent's naive
u_i = -pinv(C B) y_i (zero or nearly on plants whose outputs see the inputs only through actuator
states); ``MODULE:FACTORY`` is a user's
``factory(env) -> policy``, policy({agent: observation}) -> {agent: action}. The table (CSV, one
row per run) and the summary printed (mean over the seeds) are written atomically; the plot
shows each policy's consensus error over time (mean over the seeds).
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # entry point: choose the GL backend before MuJoCo loads
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sim._cli import require_gl

    require_gl("python -m sim.envs.evaluate")

import argparse  # noqa: E402
import importlib  # noqa: E402
import sys  # noqa: E402

import numpy as np  # noqa: E402

from .._cli import check_output, entry_point  # noqa: E402

__all__ = ["BASELINES", "evaluate", "run_episode", "format_table", "write_csv", "plot", "main"]

#: the built-in policies, by name: factory(env) -> policy
BASELINES = ("certified", "zero", "local_lqg", "proportional")
#: what runs without --policy: the certified controller and two baselines (proportional is degenerate on
#: plants whose outputs see the inputs only through actuator states: every robot's physical plant)
DEFAULT_POLICIES = ("certified", "zero", "local_lqg")

COLUMNS = ("policy", "seed", "robot", "n_agents", "seconds", "initial_consensus_error", "peak_consensus_error",
           "final_consensus_error", "reduction", "envelope_inside", "envelope_fraction", "effort", "mean_return",
           "diverged")


def _factory(name):
    from . import consensus_v0

    if callable(name):
        return name
    builtin = {"certified": consensus_v0.certified_policy, "zero": consensus_v0.zero_policy,
               "local_lqg": consensus_v0.local_lqg_policy, "proportional": consensus_v0.proportional_policy}
    if name in builtin:
        return builtin[name]
    if not isinstance(name, str) or ":" not in name:
        raise ValueError(f"--policy: expected one of {list(BASELINES)} or MODULE:FACTORY, got {name!r}")
    mod, _, attr = name.partition(":")
    try:
        fn = getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"--policy: could not load {name!r} ({type(exc).__name__}: {exc})") from None
    if not callable(fn):
        raise ValueError(f"--policy: expected {name!r} to be a callable factory(env) -> policy")
    return fn


def run_episode(env, policy, seed: int) -> dict:
    """One episode of ``policy`` on ``env`` from ``reset(seed)``: the run's figures and its
    series (t, consensus error)."""
    obs, infos = env.reset(seed=int(seed))
    if hasattr(policy, "reset"):
        policy.reset()
    total = np.zeros(env.n_agents)
    diverged = False
    while env.agents:
        obs, rew, term, trunc, infos = env.step(policy(obs))
        for a, r in rew.items():
            total[int(a.rsplit("_", 1)[1])] += r
        diverged = diverged or any(term.values())
    traj = env.trajectory()
    e = traj.consensus_error()
    u = traj.u[:-1] if traj.u.shape[0] > 1 else traj.u
    env_sum = traj.envelope
    return {"seed": int(seed), "robot": env.robot.name, "n_agents": env.n_agents, "seconds": float(traj.t[-1]),
            "initial_consensus_error": float(e[0]), "peak_consensus_error": float(e.max()),
            "final_consensus_error": float(e[-1]),
            "reduction": float(e.max() / e[-1]) if e[-1] > 0 else float("inf"),
            "envelope_inside": bool(env_sum["inside"]), "envelope_fraction": float(env_sum["fraction_inside"]),
            "effort": float(np.mean(np.sum(u ** 2, axis=2))), "mean_return": float(total.mean()),
            "diverged": bool(diverged), "series": {"t": traj.t, "consensus_error": e}}


def evaluate(policies, robot: str = "unicycle", n_agents: int | None = None, seeds=(0,), seconds=None,
             env=None, **env_kwargs) -> list[dict]:
    """Rows (one per policy and seed, :func:`run_episode`'s figures with ``policy``) of each
    policy over ``seeds`` in one env (``env``, or :func:`sim.envs.consensus_v0.parallel_env`
    of ``robot``, ``n_agents``, ``seconds`` and ``env_kwargs``).

    policies: names of :data:`BASELINES`, ``"MODULE:FACTORY"`` strings, or a dict
    {name: factory(env) -> policy}."""
    from . import consensus_v0

    if not isinstance(policies, dict):
        policies = {str(p) if not callable(p) else getattr(p, "__name__", "policy"): p for p in policies}
    if not policies:
        raise ValueError("policies: expected at least one policy")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds: expected at least one seed")
    factories = {name: _factory(p) for name, p in policies.items()}
    if env is None:
        env = consensus_v0.parallel_env(robot, n_agents, seconds=seconds, **env_kwargs)
    rows = []
    for name, make in factories.items():
        policy = make(env)
        for s in seeds:
            rows.append({"policy": name, **run_episode(env, policy, s)})
    return rows


def _mean(rows, key):
    return float(np.mean([float(r[key]) for r in rows]))


def format_table(rows) -> str:
    """A Markdown table, one line per policy: the means over its seeds."""
    out = ["| policy | seeds | final consensus error | peak / final | envelope inside (fraction) | effort | "
           "mean return |", "|---|---|---|---|---|---|---|"]
    for name in dict.fromkeys(r["policy"] for r in rows):
        rs = [r for r in rows if r["policy"] == name]
        div = sum(r["diverged"] for r in rs)
        out.append(f"| {name} | {len(rs)} | {_mean(rs, 'final_consensus_error'):.4g} | "
                   f"{_mean(rs, 'reduction'):.3g}x | {sum(r['envelope_inside'] for r in rs)}/{len(rs)} runs "
                   f"({_mean(rs, 'envelope_fraction'):.1%}) | {_mean(rs, 'effort'):.4g} | "
                   f"{_mean(rs, 'mean_return'):.4g} |" + (f" diverged: {div}" if div else ""))
    return "\n".join(out)


def write_csv(rows, path) -> None:
    """One line per run, the :data:`COLUMNS`, written atomically."""
    import csv

    from lpvctrl.atomic import atomic_output

    with atomic_output(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow([r[c] if not isinstance(r[c], float) else f"{r[c]:.6g}" for c in COLUMNS])


def plot(rows, path, title: str = "") -> None:
    """Consensus error against time, one line per policy (mean over its seeds), log scale."""
    from matplotlib.figure import Figure

    from lpvctrl.atomic import save_figure

    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    for name in dict.fromkeys(r["policy"] for r in rows):
        rs = [r for r in rows if r["policy"] == name]
        T = min(r["series"]["t"].size for r in rs)
        e = np.mean([r["series"]["consensus_error"][:T] for r in rs], axis=0)
        inside = all(r["envelope_inside"] for r in rs)
        ax.semilogy(rs[0]["series"]["t"][:T], np.maximum(e, 1e-12),
                    label=f"{name} (run {'inside' if inside else 'left'} the certified envelope)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("consensus error sqrt(mean |x_i|^2)")
    ax.set_title(title or "consensus error, mean over seeds")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path)


@entry_point("sim.envs.evaluate")
def main(argv=None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from lpvctrl.app.flags import add_exchange_arguments, check_outputs, exchange_from_args

    from ..robots import names

    ap = argparse.ArgumentParser(prog="python -m sim.envs.evaluate",
                                 description="Evaluate policies on the consensus environment over seeds")
    ap.add_argument("robot", choices=names(), help="a registered robot")
    ap.add_argument("--agents", type=int, default=None, help="number of agents (default: the robot's)")
    ap.add_argument("--seconds", type=float, default=None, help="episode length (default: the robot's)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="episode seeds (default 0 1 2)")
    ap.add_argument("--policy", nargs="+", default=list(DEFAULT_POLICIES),
                    help=f"policies: {', '.join(BASELINES)} or MODULE:FACTORY (default: {' '.join(DEFAULT_POLICIES)})")
    ap.add_argument("--controller", default=None,
                    help="controller JSON or 'published' (default: the robot's physical, certified controller)")
    ap.add_argument("--out", default=None, help="write the table here (CSV, one line per run)")
    ap.add_argument("--json", default=None, help="write the runs here (JSON, with the consensus error series)")
    ap.add_argument("--plot", default=None, help="write the consensus error plot here (PNG)")
    add_exchange_arguments(ap)  # the one declaration of the exchange flags (lpvctrl.app.flags)
    ap.add_argument("--push", type=float, default=None, metavar="FORCE_N", help="push force (hand-point robots)")
    ap.add_argument("--gust", type=float, default=None, metavar="SPEED", help="gust speed, m/s (VTOL)")
    args = ap.parse_args(argv)
    if args.agents is not None and args.agents < 2:
        ap.error(f"--agents: expected at least 2 agents, got {args.agents}")
    if args.seconds is not None and not args.seconds > 0:
        ap.error(f"--seconds: expected a positive duration, got {args.seconds}")
    if args.exchange_seed is not None:
        ap.error("--exchange-seed: not used here (each episode's exchange is seeded by its --seeds entry)")
    check_outputs(args, {"out": ".csv", "json": ".json", "plot": ".png"})
    from ..exchange import DEFAULT_PERIOD

    prof = exchange_from_args(args, DEFAULT_PERIOD)
    ex = (dict(exchange_period=0.0) if prof is None else
          dict(exchange_period=prof.period, transport=prof.transport, packet_loss=prof.packet_loss,
               max_losses=prof.max_losses, jitter=prof.jitter))
    factories = {p: _factory(p) for p in args.policy}
    rows = evaluate(factories, args.robot, args.agents, seeds=args.seeds, seconds=args.seconds,
                    controller=args.controller, push=args.push, gust=args.gust, **ex)
    print(format_table(rows))
    first = rows[0]
    print(f"{args.robot} x{first['n_agents']}, {first['seconds']:g} s, seeds {args.seeds}; envelope: what the "
          f"certified controller's certificate covers (sim.envelope)")
    if args.out:
        write_csv(rows, args.out)
        print(f"wrote {args.out}")
    if args.json:
        import lpvctrl

        lpvctrl.write_json_atomic([{**{k: v for k, v in r.items() if k != "series"},
                                    "series": {k: np.asarray(v).tolist() for k, v in r["series"].items()}}
                                   for r in rows], args.json)
        print(f"wrote {args.json}")
    if args.plot:
        plot(rows, args.plot, title=f"{args.robot} x{first['n_agents']}: consensus error, mean over seeds "
                                    f"{args.seeds}")
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
