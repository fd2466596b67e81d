"""Physics run against the network simulation (lpvctrl's DDE integrator) of the same scenario.

The same initial plant states, the same switching sequence, the same schedule and the
disturbance that the physical event is equivalent to in the LPV model:
- unicycle, paper-faithful mode (b) (rho1 = 5 sin t exogenous, so the network simulation can
  use the same schedule): a world force F on a servo-driven body is a velocity disturbance
  F / kv, i.e. w_i = diag(1, 1/d) R(phi_i)^T F / kv while the push lasts (B1 = B2);
- VTOL: a vertical air-mass gust W_z (m/s) shifts the body-normal airspeed, so it enters as
  w_1..3 = A(rho)[0:3, 1] * W_z * 3.28084 (ft/s), with rho frozen at trim.
``python -m sim.compare {unicycle|vtol} [--out FILE.json] [--plot PNG]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import lpvctrl

from .closedloop import Trajectory, consensus_summary, unicycle_orbit, vtol_gust
from .vtol import FT_PER_M

__all__ = ["network_run", "compare", "main"]


def _netsim():
    """lpvctrl's network simulator and signal builders (public namespaces of lpvctrl)."""
    return lpvctrl.netsim, lpvctrl.signals


def network_run(traj: Trajectory, plant, controller, disturbance=None):
    """The network simulation of ``traj``'s scenario: same x0, sigma sequence, schedule.

    disturbance: callable t -> (N, nw) or None. Returns the netsim result (arrays time first).
    """
    netsim, signals = _netsim()
    change = np.flatnonzero(np.diff(traj.sigma)) + 1
    idx = np.concatenate([[0], change])
    switching = signals.explicit_switching(traj.t[idx], traj.sigma[idx], traj.patterns.shape[0])
    if plant.name == "unicycle":
        if traj.events.get("mode") != "exogenous":
            raise ValueError("traj: the network comparison needs the exogenous-rho1 mode (b); "
                             "the physical mode's measured rho1 breaks the rate bound")
        schedule = signals.paper_schedule("unicycle")
    else:
        schedule = signals.constant_schedule([traj.events["rho_trim"]], plant.params)
    net = netsim.Network(plant, controller, list(traj.patterns))
    dist = None if disturbance is None else signals.disturbance_function(disturbance, full=True)
    return netsim.simulate(net, schedule, switching, float(traj.t[-1]), step=traj.control_dt / 2,
                           disturbance=dist, x0=traj.x[0], xk0=np.zeros_like(traj.x[0]))


def _unicycle_push_w(traj: Trajectory, model, plant):
    """w(t) (N, 2) equivalent to the push force on the servo-driven body (see module doc)."""
    ev = traj.events
    i = ev["push_agent"]
    t0, t1 = ev["push_window"]
    F = np.asarray(ev["push_force_N"], dtype=float)
    kv = -model.actuator(f"agent{i}/servo_x").biasprm[2]
    d = float(model.site_pos[model.site(f"agent{i}/hand").id][0])
    qa = model.joint(f"agent{i}/yaw").qposadr[0]
    phi_t = traj.qpos[:, qa]
    N = traj.n_agents

    def w(t):
        out = np.zeros((N, plant.nw))
        if t0 <= t < t1:
            phi = np.interp(t, traj.t, phi_t)
            c, s = np.cos(phi), np.sin(phi)
            v = F / kv
            out[i] = [c * v[0] + s * v[1], (-s * v[0] + c * v[1]) / d]
        return out

    return w


def _vtol_gust_w(traj: Trajectory, plant):
    ev = traj.events
    t0, t1 = ev["gust_window"]
    mask = np.zeros(traj.n_agents, dtype=bool)
    mask[ev["gust_agents"]] = True
    wz = float(ev["gust_wind_mps"][1]) * FT_PER_M
    col = plant.part("A_a1", [ev["rho_trim"]])[:3, 1]
    if float(ev["gust_wind_mps"][0]) != 0.0:
        raise ValueError("gust: only vertical gusts are mapped to w in this comparison")

    def w(t):
        out = np.zeros((traj.n_agents, plant.nw))
        if t0 <= t < t1:
            out[mask, :3] = col * wz
        return out

    return w


def compare(robot: str, n_agents: int | None = None, seconds: float | None = None, rng=0,
            controller: str | Path | None = None) -> dict:
    """Physics and network simulation of the same scenario; their consensus errors over time.

    controller: a controller file (None: the published gains)."""
    from .closedloop import load_controller_for
    from .scenes import build_scene

    if robot not in ("unicycle", "vtol"):
        raise ValueError(f"robot: expected 'unicycle' or 'vtol', got {robot!r}")
    ctrl, plant = load_controller_for(robot, controller)
    if robot == "unicycle":
        traj = unicycle_orbit(ctrl, n_agents or 5, seconds or 10.0, rng=rng, mode="exogenous")
        w = _unicycle_push_w(traj, build_scene("unicycle", traj.n_agents).model, plant)
        after = traj.events["push_window"][0]
    else:
        traj = vtol_gust(ctrl, n_agents or 4, seconds or 16.0, rng=rng)
        w = _vtol_gust_w(traj, plant)
        after = traj.events["gust_window"][0]
    res = network_run(traj, plant, ctrl, w)
    e_net = np.sqrt(np.mean(np.sum(res.x ** 2, axis=2), axis=1))
    e_net_on_t = np.interp(traj.t, res.t, e_net)
    e_phys = traj.consensus_error()
    diff = np.abs(e_phys - e_net_on_t)
    summ = consensus_summary(traj, after)
    stride = max(1, int(round(0.1 / traj.control_dt)))
    return {
        "robot": robot, "n_agents": traj.n_agents, "scenario": traj.events,
        "controller": str(controller) if controller is not None else "published",
        "physics": {k: summ[k] for k in ("initial", "peak_after_disturbance", "t_peak", "final",
                                         "settling_time_5pct")},
        "network_peak_after_disturbance": float(e_net_on_t[traj.t >= after].max()),
        "network_final": float(e_net_on_t[-1]),
        "max_abs_difference": float(diff.max()),
        "max_difference_relative_to_peak": float(diff.max() / max(e_net_on_t.max(), 1e-300)),
        "series": {"t": traj.t[::stride].round(4).tolist(),
                   "physics": e_phys[::stride].tolist(), "network": e_net_on_t[::stride].tolist()},
    }


def plot(rep: dict, path: str | Path) -> Path:

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    s = rep["series"]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(s["t"], s["physics"], label="MuJoCo physics")
    ax.plot(s["t"], s["network"], "--", label="network simulation (LPV DDE)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("consensus error sqrt(mean |x_i|^2)")
    ax.set_title(f"{rep['robot']} x{rep['n_agents']}: physics vs network simulation")
    ax.legend()
    fig.tight_layout()
    return lpvctrl.save_figure(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.compare", description=__doc__.splitlines()[0])
    ap.add_argument("robot", choices=["unicycle", "vtol"])
    ap.add_argument("--controller", default=None, help="controller JSON (default: published gains)")
    ap.add_argument("--agents", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--out", default=None)
    ap.add_argument("--plot", default=None)
    args = ap.parse_args(argv)
    rep = compare(args.robot, args.agents, args.seconds, controller=args.controller)
    print(f"{args.robot}: physics peak {rep['physics']['peak_after_disturbance']:.4g}, final "
          f"{rep['physics']['final']:.4g}; network peak {rep['network_peak_after_disturbance']:.4g}, final "
          f"{rep['network_final']:.4g}; max |difference| {rep['max_abs_difference']:.3g} "
          f"({rep['max_difference_relative_to_peak']:.2%} of the peak)")
    if args.out:
        lpvctrl.write_json_atomic(rep, args.out)
    png = plot(rep, args.plot or Path("renders") / f"compare_{args.robot}.png")
    print(f"wrote {png}" + (f" and {args.out}" if args.out else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
