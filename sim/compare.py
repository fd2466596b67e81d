"""Physics run against the network simulation (lpvctrl's DDE integrator) of the same scenario.

Two results in one layout (:mod:`sim.metrics`: time first, per agent): a physics
:class:`sim.loop.Trajectory` and a network ``lpvctrl.SimResult``. :func:`network_twin`
replays a physics run in the network simulator with the same initial plant states, the same
``Switching`` (as applied), the same schedule and the disturbance that the physical event is
equivalent to in the LPV model (``Robot.network_inputs``: e.g. a push force on a servo-driven
body as a velocity disturbance, a gust as a shift of the airspeed); :func:`compare` compares two
finished results by the shared consensus metric.

``python -m sim.compare ROBOT [--controller FILE.json] [--agents N] [--seconds T] [--out FILE.json]
[--plot PNG]``.
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # entry point: choose the GL backend before MuJoCo loads
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sim._cli import require_gl

    require_gl("python -m sim.compare")  # an unavailable backend: one line and exit 2, not a traceback

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import lpvctrl  # noqa: E402

from ._cli import check_finite_args, check_output, entry_point  # noqa: E402
from .metrics import consensus_error, rho_per_agent  # noqa: E402

__all__ = ["network_twin", "compare", "run_comparison", "plot", "main"]


def network_twin(traj, plant, controller):
    """The network simulation of ``traj``'s scenario: same x0, switching, schedule, and the
    robot's equivalent disturbance. Returns an ``lpvctrl.SimResult`` (arrays time first)."""
    schedule, w = traj.robot.network_inputs(traj, traj.scene.model, plant)
    net = lpvctrl.Network(plant, controller, list(traj.patterns))
    dist = None if w is None else lpvctrl.signals.disturbance_function(w, full=True)
    return lpvctrl.simulate(net, schedule, traj.switching, float(traj.t[-1]), step=traj.control_dt / 2,
                            disturbance=dist, x0=traj.x[0], xk0=np.zeros_like(traj.x[0]))


def compare(phys, net, after: float = 0.0) -> dict:
    """Compare two results on ``phys``'s time grid: the consensus errors (``sim.metrics``), the
    switching and the per-agent scheduling parameters. ``after``: when the disturbance starts."""
    t = np.asarray(phys.t, dtype=float)
    e_phys = consensus_error(phys.x)
    e_net = np.interp(t, net.t, consensus_error(net.x))
    diff = np.abs(e_phys - e_net)
    sel = t >= min(after, t[-1])
    i_peak = int(np.flatnonzero(sel)[0] + np.argmax(e_phys[sel]))
    # the other result's samples at phys's instants (nearest grid point)
    j = np.clip(np.searchsorted(net.t, t - 1e-9), 0, len(net.t) - 1)
    rho_p, rho_n = rho_per_agent(phys), rho_per_agent(net)[j]
    stride = max(1, int(round(0.1 / float(np.median(np.diff(t)))))) if t.size > 1 else 1
    return {
        "physics": {"initial": float(e_phys[0]), "peak_after_disturbance": float(e_phys[sel].max()),
                    "t_peak": float(t[i_peak]), "final": float(e_phys[-1])},
        "network_peak_after_disturbance": float(e_net[sel].max()),
        "network_final": float(e_net[-1]),
        "max_abs_difference": float(diff.max()),
        "max_difference_relative_to_peak": float(diff.max() / max(e_net.max(), 1e-300)),
        "switching_agreement": float(np.mean(np.asarray(net.sigma)[j] == np.asarray(phys.sigma))),
        "max_abs_rho_difference": float(np.max(np.abs(rho_p - rho_n))),
        "series": {"t": t[::stride].round(4).tolist(), "physics": e_phys[::stride].tolist(),
                   "network": e_net[::stride].tolist()},
    }


def run_comparison(robot, n_agents: int | None = None, seconds: float | None = None, rng=0,
                   controller: str | Path | None = None) -> dict:
    """Run ``robot``'s scenario in the physics (with ``Robot.compare_kwargs``), replay it with
    :func:`network_twin` and :func:`compare` the two. controller: a file (None: published gains)."""
    from .closedloop import consensus_summary, load_controller_for, run_scenario
    from .robots import get

    r = get(robot)
    ctrl, plant = load_controller_for(r, controller)
    traj = run_scenario(r, ctrl, n_agents, seconds or r.default("compare_seconds"), rng=rng, plant=plant,
                        **r.compare_kwargs())
    after = r.disturbance_start(traj.events)
    rep = compare(traj, network_twin(traj, plant, ctrl), after)
    summ = consensus_summary(traj, after)
    rep["physics"]["settling_time_5pct"] = summ["settling_time_5pct"]
    return {"robot": r.name, "n_agents": traj.n_agents, "scenario": traj.events,
            "controller": str(controller) if controller is not None else "published", **rep}


def plot(rep: dict, path: str | Path) -> Path:
    from matplotlib.figure import Figure

    path = Path(path)
    s = rep["series"]
    fig = Figure(figsize=(7, 3.6))
    ax = fig.subplots()
    ax.plot(s["t"], s["physics"], label="MuJoCo physics")
    ax.plot(s["t"], s["network"], "--", label="network simulation (LPV DDE)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("consensus error sqrt(mean |x_i|^2)")
    ax.set_title(f"{rep['robot']} x{rep['n_agents']}: physics vs network simulation")
    ax.legend()
    fig.tight_layout()
    return lpvctrl.save_figure(fig, path)


def run(robot, out=None, plot_path=None, n_agents=None, seconds=None, controller=None, rng=0):
    """:func:`run_comparison`, JSON at ``out`` (if given) and the plot (default
    renders/compare_ROBOT.png). Returns (report, png path)."""
    rep = run_comparison(robot, n_agents, seconds, rng=rng, controller=controller)
    if out:
        lpvctrl.write_json_atomic(rep, out)
    png = plot(rep, plot_path or Path("renders") / f"compare_{rep['robot']}.png")
    return rep, png


@entry_point("sim.compare")
def main(argv=None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from lpvctrl.app.flags import add_seed_arguments, check_outputs

    from .robots import names

    ap = argparse.ArgumentParser(prog="python -m sim.compare", description=__doc__.splitlines()[0])
    ap.add_argument("robot", choices=names(), help="a registered robot (e.g. unicycle)")
    ap.add_argument("--controller", default=None, help="controller JSON (default: published gains)")
    ap.add_argument("--agents", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=None)
    add_seed_arguments(ap)
    ap.add_argument("--out", default=None, help="write the comparison report JSON here")
    ap.add_argument("--plot", default=None, help="write the comparison plot PNG here")
    args = ap.parse_args(argv)
    check_finite_args(args)
    if args.agents is not None and args.agents < 2:
        ap.error(f"--agents: expected at least 2 agents, got {args.agents}")
    check_outputs(args, {"out": ".json", "plot": ".png"})
    rep, png = run(args.robot, args.out, args.plot, args.agents, args.seconds, args.controller, args.seed)
    print(f"{args.robot}: physics peak {rep['physics']['peak_after_disturbance']:.4g}, final "
          f"{rep['physics']['final']:.4g}; network peak {rep['network_peak_after_disturbance']:.4g}, final "
          f"{rep['network_final']:.4g}; max |difference| {rep['max_abs_difference']:.3g} "
          f"({rep['max_difference_relative_to_peak']:.2%} of the peak)")
    print(f"wrote {png}" + (f" and {args.out}" if args.out else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
