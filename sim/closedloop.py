"""Physics closed loop: MuJoCo + per-agent distributed controller + delayed neighbour exchange.

One loop for both robots. Every control period T_c = k h (k an integer, checked) each agent i
    1. measures y_i and its scheduling parameter rho_i from the physics,
    2. receives its neighbours' controller states delayed by tau(rho(t)) from the one history
       buffer (``lpvctrl.DelayBuffer``; the j = i term is its own delayed state),
    3. computes u_i = Ca x_k,i + sum_j P^sigma_ij Cb x_k,j(t - tau) + Da y_i,
    4. advances x_k,i' = Ma x_k,i + sum_j P^sigma_ij Mb x_k,j(t - tau) + Ba y_i over T_c (RK4,
       neighbour term and y held),
then the physics takes k steps of h (the VTOL's aerodynamic forces are recomputed every step).
sigma(t) switches at random among the pattern family every ``switch_period`` seconds.

Scenarios (MATH §7.1 "orbiting formation", §7.2): :func:`unicycle_orbit` (N unicycles orbiting
the obstacle, one pushed) and :func:`vtol_gust` (N VTOLs in trimmed flight, some hit by a gust).

``python -m sim.closedloop {unicycle|vtol} [--controller FILE.json] [--agents N] [--seconds T]
[--out FILE.json]`` prints and writes the consensus-error summary.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

import lpvctrl

from .scenes import Scene, build_scene
from .unicycle import SchedulingMonitor, UnicycleInterface, orbit_slots
from .vtol import VtolInterface, rho_to_airspeed

__all__ = [
    "control_substeps", "pattern_family", "Trajectory", "Agents", "UnicycleOrbit", "VtolGust",
    "simulate", "unicycle_orbit", "vtol_gust", "consensus_summary", "load_controller_for", "main",
]


def control_substeps(control_dt: float, physics_dt: float) -> int:
    """k = control_dt / physics_dt, which must be a positive integer (within 1e-9 relative)."""
    if not (control_dt > 0 and math.isfinite(control_dt)):
        raise ValueError(f"control_dt: expected a positive number of seconds, got {control_dt!r}")
    ratio = control_dt / physics_dt
    k = int(round(ratio))
    if k < 1 or abs(ratio - k) > 1e-9 * max(1.0, ratio):
        raise ValueError(
            f"control_dt: expected an integer multiple of the physics timestep {physics_dt!r} s, "
            f"got {control_dt!r} s (ratio {ratio:.6g}); use e.g. {max(k, 1) * physics_dt!r}"
        )
    return k


def pattern_family(plant, n_agents: int) -> np.ndarray:
    """Switching family (m, N, N): the plant's own patterns when N matches, else the circulants
    (45) with sigma = 1 and 2 (sigma = 1 only for N = 3, 4), eigenvalues in [0, 2] for any N."""
    if n_agents < 2:
        raise ValueError(f"n_agents: expected at least 2 agents, got {n_agents}")
    if plant.patterns.N == n_agents:
        return np.asarray(plant.patterns.matrices)
    if n_agents == 2:
        return np.array([[[1.0, -1.0], [-1.0, 1.0]]])
    sigmas = [s for s in (1, 2) if s <= (n_agents - 1) // 2]
    return np.stack([lpvctrl.circulant(n_agents, s) for s in sigmas])


@dataclass
class Trajectory:
    """A finished closed-loop run, sampled every control period (time axis first).

    t: (T,); x: (T, N, n) LPV state; u: (T, N, nu); rho: (T, N, s); sigma: (T,) topology index;
    tau: (T,); qpos: (T, nq) for rendering; positions: (T, N, 3) agent marker positions;
    patterns: (m, N, N); monitor: report of the measured scheduling parameter against its box and rate bound.
    """

    robot: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    rho: np.ndarray
    sigma: np.ndarray
    tau: np.ndarray
    qpos: np.ndarray
    positions: np.ndarray
    patterns: np.ndarray
    control_dt: float
    physics_dt: float
    wall_s: float = 0.0
    monitor: dict = field(default_factory=dict)
    events: dict = field(default_factory=dict)

    @property
    def n_agents(self) -> int:
        return self.x.shape[1]

    def consensus_error(self) -> np.ndarray:
        """sqrt(mean_i |x_i|^2): (T,). Every agent goes to x = 0 (lambda = 0 is in the spectrum)."""
        return np.sqrt(np.mean(np.sum(self.x ** 2, axis=2), axis=1))

    def disagreement(self) -> np.ndarray:
        """sqrt(mean_i |x_i - mean_j x_j|^2): (T,)."""
        dev = self.x - self.x.mean(axis=1, keepdims=True)
        return np.sqrt(np.mean(np.sum(dev ** 2, axis=2), axis=1))


class Agents:
    """What the loop needs from a robot population (implemented by the scenarios below)."""

    robot: str
    scene: Scene
    model: mujoco.MjModel
    nu: int
    ny: int

    def reset(self, data: mujoco.MjData, rng: np.random.Generator) -> None: ...
    def measure(self, data, t) -> tuple[np.ndarray, np.ndarray]: ...  # x (N, n), y (N, ny)
    def scheduling(self, data, t) -> tuple[np.ndarray, np.ndarray]: ...  # rho_i (N, s), rho_delay (s,)
    def actuate(self, data, t, u) -> None: ...
    def physics_substep(self, data, t) -> None: ...
    def positions(self, data) -> np.ndarray: ...  # (N, 3)


class UnicycleOrbit(Agents):
    """N unicycles orbiting the obstacle (MATH §7.1): slots on a circle of radius ``radius``
    turning at ``omega``; LPV state = slot error in the body frame; feedforward cancels the slot
    motion; rho1 = measured yaw rate (``mode="physical"``) or 5 sin t (``"exogenous"``),
    rho2 = |cos 5t|; agent ``push_agent`` is pushed by a world force ``push_force`` (N) during
    [push_start, push_start + push_duration). omega_limit saturates and omega_rate_limit
    (rad/s^2) rate-limits the commanded yaw rate, keeping rho1 inside the design box and rate
    bound by construction (MATH §7.1 a); None: only monitored."""

    robot = "unicycle"
    nu = ny = 2

    def __init__(self, n_agents: int, radius: float | None = None, speed: float = 1.0,
                 mode: str = "physical", init_error: float = 0.15, push_agent: int = 0,
                 push_start: float = 4.0, push_duration: float = 0.3,
                 push_force=(0.0, 60.0), omega_limit: float | None = 5.0,
                 omega_rate_limit: float | None = None):
        self.n = int(n_agents)
        self.radius = float(radius) if radius is not None else max(2.0, 0.45 * self.n / (2 * np.pi))
        self.omega = speed / self.radius
        self.scene = build_scene("unicycle", self.n)
        self.model = self.scene.model
        self.iface = UnicycleInterface(self.model, self.n, mode=mode, omega_limit=omega_limit)
        self.mode = mode
        self.init_error = init_error
        self.push_agent = push_agent
        self.push = (push_start, push_start + push_duration)
        self.push_force = np.asarray(push_force, dtype=float)
        self.push_body = self.iface.body[push_agent] if push_agent is not None else None
        self.monitor = SchedulingMonitor(-5.0, 5.0, 5.0)
        self.omega_rate_limit = omega_rate_limit
        self._last_omega = None
        self._t_last = None

    def events(self) -> dict:
        return {"push_agent": self.push_agent, "push_window": list(self.push),
                "push_force_N": self.push_force.tolist(), "orbit_radius": self.radius,
                "orbit_rate": self.omega, "mode": self.mode,
                "omega_limit": self.iface.omega_limit, "omega_rate_limit": self.omega_rate_limit}

    def reset(self, data, rng):
        r, rdot = orbit_slots(0.0, self.n, self.radius, self.omega)
        phi = np.arctan2(rdot[:, 1], rdot[:, 0]) + rng.uniform(-0.2, 0.2, self.n)
        err = rng.uniform(-self.init_error, self.init_error, (self.n, 2))
        self.iface.place(data, r + err, phi)
        mujoco.mj_forward(self.model, data)
        self.monitor = SchedulingMonitor(-5.0, 5.0, 5.0)
        self._last_omega = None

    def _rho1(self, data, t):
        if self.mode == "exogenous":
            return np.full(self.n, 5.0 * np.sin(t))
        return self.iface.yaw_rate(data)

    def measure(self, data, t):
        r, _ = orbit_slots(t, self.n, self.radius, self.omega)
        x = self.iface.state(data, r)
        return x, x.copy()

    def scheduling(self, data, t):
        rho1 = self._rho1(data, t)
        rho2 = abs(math.cos(5.0 * t))
        rho = np.stack([np.clip(rho1, -5.0, 5.0), np.full(self.n, rho2)], axis=1)
        return rho, np.array([0.0, rho2])

    def actuate(self, data, t, u):
        _, rdot = orbit_slots(t, self.n, self.radius, self.omega)
        u_tot = u + self.iface.feedforward(data, rdot)
        if self.omega_rate_limit is not None and self.mode == "physical":
            if self._last_omega is not None:
                dmax = self.omega_rate_limit * (t - self._t_last)
                u_tot[:, 1] = np.clip(u_tot[:, 1], self._last_omega - dmax, self._last_omega + dmax)
            else:
                u_tot[:, 1] = self.iface.yaw_rate(data)
            self._last_omega, self._t_last = u_tot[:, 1].copy(), t
        self.iface.apply(data, u_tot, rho1_exo=self._rho1(data, t) if self.mode == "exogenous" else None)

    def after_control(self, data, t, control_dt):
        self.monitor.update(self.iface.yaw_rate(data), control_dt)

    def physics_substep(self, data, t):
        if self.push_body is None:
            return
        on = self.push[0] <= t < self.push[1]
        data.xfrc_applied[self.push_body, :2] = self.push_force if on else 0.0

    def positions(self, data):
        p = data.site_xpos[self.iface.site_hand].copy()
        return p


class VtolGust(Agents):
    """N VTOLs in trimmed level flight at ``rho_trim`` (airspeed U0), agents ``gust_agents``
    hit by an air-mass gust ``gust_wind`` = (W_x, W_z) m/s during [gust_start, gust_end).
    rho_i from each agent's measured airspeed; the delay uses the mean rho."""

    robot = "vtol"
    nu, ny = 2, 1

    def __init__(self, n_agents: int, plant, rho_trim: float = 0.6825, gust_agents=(0, 1),
                 gust_wind=(0.0, 3.0), gust_start: float = 1.0, gust_end: float = 3.0,
                 mode: str = "physics"):
        self.n = int(n_agents)
        self.scene = build_scene("vtol", self.n)
        self.model = self.scene.model
        self.iface = VtolInterface(self.model, plant, self.n, mode=mode)
        self.rho_trim = float(rho_trim)
        self.U0 = float(rho_to_airspeed(rho_trim))
        self.gust_mask = np.zeros(self.n, dtype=bool)
        self.gust_mask[[g for g in gust_agents if g < self.n]] = True
        self.gust = np.asarray(gust_wind, dtype=float)
        self.gust_window = (gust_start, gust_end)
        self.u = np.zeros((self.n, 2))
        box = plant.box
        self._monitor_args = (float(box.lower[0]), float(box.upper[0]), float(box.rate[0]))
        self.monitor = SchedulingMonitor(*self._monitor_args)

    def events(self) -> dict:
        return {"gust_agents": np.flatnonzero(self.gust_mask).tolist(), "gust_window": list(self.gust_window),
                "gust_wind_mps": self.gust.tolist(), "rho_trim": self.rho_trim, "U0_mps": self.U0}

    def wind(self, t):
        w = np.zeros((self.n, 2))
        if self.gust_window[0] <= t < self.gust_window[1]:
            w[self.gust_mask] = self.gust
        return w

    def reset(self, data, rng):
        self.iface.set_trim(data, self.U0)
        self.u = np.zeros((self.n, 2))
        self.monitor = SchedulingMonitor(*self._monitor_args)
        mujoco.mj_forward(self.model, data)

    def measure(self, data, t):
        x = self.iface.state(data, self.U0)
        return x, x[:, 1:2].copy()

    def scheduling(self, data, t):
        rho = self.iface.rho(data, self.wind(t))[:, None]
        return rho, np.array([float(rho.mean())])

    def actuate(self, data, t, u):
        self.u = np.asarray(u, dtype=float).copy()

    def after_control(self, data, t, control_dt):
        # unclipped measured rho, so that leaving the box is seen
        from .vtol import airspeed_to_rho
        self.monitor.update(airspeed_to_rho(self.iface.airspeed(data, self.wind(t))), control_dt)

    def physics_substep(self, data, t):
        wind = self.wind(t)
        self.iface.apply(data, self.iface.rho(data, wind), self.U0, self.u, wind=wind)

    def positions(self, data):
        return np.stack([data.xpos[self.model.body(f"agent{i}/airframe").id] for i in range(self.n)])


def _rk4_linear(Ma, x, f, h):
    """RK4 of x' = Ma x + f over h with f held; Ma (N, n, n), x, f (N, n)."""
    def rhs(z):
        return np.einsum("nij,nj->ni", Ma, z) + f
    k1 = rhs(x)
    k2 = rhs(x + 0.5 * h * k1)
    k3 = rhs(x + 0.5 * h * k2)
    k4 = rhs(x + h * k3)
    return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate(agents: Agents, controller, plant, seconds: float, control_dt: float = 0.01,
             switch_period: float = 1.0, rng: np.random.Generator | int | None = 0,
             patterns: np.ndarray | None = None, progress: bool = False) -> Trajectory:
    """Run the closed loop for ``seconds`` and return the :class:`Trajectory`.

    controller: an ``lpvctrl.Controller`` for ``plant``; patterns: (m, N, N) switching family
    (default :func:`pattern_family`); switch_period: sigma is redrawn uniformly at random this
    often; rng: seed or Generator (same seed, same run).
    """
    import time

    controller.check_plant(plant)
    if controller.plant_name != plant.name:
        raise ValueError(f"controller: designed for plant {controller.plant_name!r}, "
                         f"expected one for {plant.name!r}")
    rng = np.random.default_rng(rng)
    model = agents.model
    N = agents.n
    h = model.opt.timestep
    k = control_substeps(control_dt, h)
    if not seconds > 0:
        raise ValueError(f"seconds: expected a positive duration, got {seconds!r}")
    pats = pattern_family(plant, N) if patterns is None else np.asarray(patterns, dtype=float)
    if pats.ndim != 3 or pats.shape[1:] != (N, N):
        raise ValueError(f"patterns: expected shape (m, {N}, {N}), got {pats.shape}")
    steps = int(round(seconds / control_dt))
    per_switch = max(1, int(round(switch_period / control_dt)))
    n = controller.n
    data = mujoco.MjData(model)
    agents.reset(data, rng)
    buf = lpvctrl.DelayBuffer(N, n, history=plant.delay.tau_bar + 4 * control_dt, dt=control_dt)
    buf.set_history(np.zeros((N, n)))
    xk = np.zeros((N, n))
    T = steps + 1
    out_t = np.zeros(T)
    out_x = np.zeros((T, N, n))
    out_u = np.zeros((T, N, controller.nu))
    out_rho = np.zeros((T, N, plant.s))
    out_sig = np.zeros(T, dtype=int)
    out_tau = np.zeros(T)
    out_q = np.zeros((T, model.nq))
    out_p = np.zeros((T, N, 3))
    sigma = int(rng.integers(pats.shape[0]))
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=steps, desc=f"physics {agents.robot} x{N}", unit="tick", leave=False)
    wall0 = time.perf_counter()
    for s in range(T):
        t = s * control_dt
        if s and s % per_switch == 0:
            sigma = int(rng.integers(pats.shape[0]))
        x, y = agents.measure(data, t)
        rho_i, rho_delay = agents.scheduling(data, t)
        tau = float(plant.delay.tau(rho_delay))
        buf.push(t, xk)
        xd = buf.at(t - tau)
        nb = pats[sigma] @ xd
        g = controller.at_many(rho_i)
        u = (np.einsum("nij,nj->ni", g["Ca"], xk) + np.einsum("nij,nj->ni", g["Cb"], nb)
             + np.einsum("nij,nj->ni", g["Da"], y))
        out_t[s], out_x[s], out_u[s], out_rho[s] = t, x, u, rho_i
        out_sig[s], out_tau[s], out_q[s], out_p[s] = sigma, tau, data.qpos, agents.positions(data)
        if not np.all(np.isfinite(u)):
            raise FloatingPointError(f"closed loop diverged at t = {t:.3f} s (non-finite input)")
        if s == steps:
            break
        f = np.einsum("nij,nj->ni", g["Mb"], nb) + np.einsum("nij,nj->ni", g["Ba"], y)
        xk = _rk4_linear(g["Ma"], xk, f, control_dt)
        agents.actuate(data, t, u)
        for j in range(k):
            agents.physics_substep(data, t + j * h)
            mujoco.mj_step(model, data)
        agents.after_control(data, t + control_dt, control_dt)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    wall = time.perf_counter() - wall0
    warn = {mujoco.mjtWarning(i).name: int(data.warning[i].number)
            for i in range(len(data.warning)) if data.warning[i].number}
    if warn:
        raise RuntimeError(f"MuJoCo warnings during the closed loop: {warn}")
    mon = agents.monitor.report() if agents.monitor is not None else {}
    return Trajectory(robot=agents.robot, t=out_t, x=out_x, u=out_u, rho=out_rho, sigma=out_sig,
                      tau=out_tau, qpos=out_q, positions=out_p, patterns=pats, control_dt=control_dt,
                      physics_dt=h, wall_s=wall, monitor=mon, events=agents.events())


def unicycle_orbit(controller, n_agents: int = 5, seconds: float = 12.0, rng=0, **kw) -> Trajectory:
    """The orbiting-formation scenario with N unicycles (one pushed at t = 4 s)."""
    plant = lpvctrl.load_plant("unicycle")
    sim_kw = {k: kw.pop(k) for k in ("control_dt", "switch_period", "progress", "patterns") if k in kw}
    return simulate(UnicycleOrbit(n_agents, **kw), controller, plant, seconds, rng=rng, **sim_kw)


def vtol_gust(controller, n_agents: int = 4, seconds: float = 15.0, rng=0, **kw) -> Trajectory:
    """N VTOLs returning to trim after a gust (agents 0 and 1, 3 m/s updraft, 1 s to 3 s)."""
    plant = lpvctrl.load_plant("vtol")
    sim_kw = {k: kw.pop(k) for k in ("control_dt", "switch_period", "progress", "patterns") if k in kw}
    return simulate(VtolGust(n_agents, plant, **kw), controller, plant, seconds, rng=rng, **sim_kw)


def consensus_summary(traj: Trajectory, after: float) -> dict:
    """Consensus error figures: peak after ``after`` s, final value, settling time (from the peak
    to the last time e > final + 5 % (peak - final)), time series decimated to 0.1 s."""
    e = traj.consensus_error()
    dis = traj.disagreement()
    sel = traj.t >= min(after, traj.t[-1])
    peak = float(e[sel].max())
    i_peak = int(np.flatnonzero(sel)[0] + np.argmax(e[sel]))
    above = np.flatnonzero(e > e[-1] + 0.05 * (peak - e[-1]))
    settle = float(traj.t[above[-1]] - traj.t[i_peak]) if above.size and above[-1] > i_peak else 0.0
    stride = max(1, int(round(0.1 / traj.control_dt)))
    return {
        "robot": traj.robot, "n_agents": traj.n_agents, "seconds": float(traj.t[-1]),
        "initial": float(e[0]), "peak_after_disturbance": peak, "t_peak": float(traj.t[i_peak]),
        "final": float(e[-1]), "final_disagreement": float(dis[-1]),
        "settling_time_5pct": settle, "switches": int(np.count_nonzero(np.diff(traj.sigma))),
        "realtime_factor": float(traj.t[-1] / traj.wall_s) if traj.wall_s else None,
        "scheduling_monitor": traj.monitor, "events": traj.events,
        "series": {"t": traj.t[::stride].round(4).tolist(), "consensus_error": e[::stride].tolist(),
                   "disagreement": dis[::stride].tolist()},
    }


def load_controller_for(robot: str, path: str | Path | None):
    """The controller from ``path`` (or the published gains when None), checked against the
    robot's plant: a controller for the other plant is a clear error."""
    if robot not in ("unicycle", "vtol"):
        raise ValueError(f"robot: expected 'unicycle' or 'vtol', got {robot!r}")
    plant = lpvctrl.load_plant(robot)
    ctrl = lpvctrl.published_controller(robot) if path is None else lpvctrl.load_controller(path)
    if ctrl.plant_name != plant.name:
        raise ValueError(f"controller file {path}: designed for plant {ctrl.plant_name!r}, "
                         f"expected a controller for {robot!r}")
    ctrl.check_plant(plant)
    return ctrl, plant


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.closedloop",
                                 description="Physics closed loop with the distributed controller")
    ap.add_argument("robot", choices=["unicycle", "vtol"])
    ap.add_argument("--controller", default=None, help="controller JSON (default: published gains)")
    ap.add_argument("--agents", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the consensus summary JSON here")
    args = ap.parse_args(argv)
    ctrl, _ = load_controller_for(args.robot, args.controller)
    if args.agents is not None and args.agents < 2:
        ap.error(f"--agents: expected at least 2 agents, got {args.agents}")
    if args.robot == "unicycle":
        traj = unicycle_orbit(ctrl, args.agents or 5, args.seconds or 12.0, rng=args.seed, progress=True)
        summ = consensus_summary(traj, after=traj.events["push_window"][0])
    else:
        traj = vtol_gust(ctrl, args.agents or 4, args.seconds or 15.0, rng=args.seed, progress=True)
        summ = consensus_summary(traj, after=traj.events["gust_window"][0])
    keys = ("initial", "peak_after_disturbance", "t_peak", "final", "final_disagreement",
            "settling_time_5pct", "switches", "realtime_factor")
    print(f"{args.robot} x{traj.n_agents}: " + ", ".join(f"{k} = {summ[k]:.4g}" for k in keys))
    if summ["scheduling_monitor"]:
        print("scheduling monitor:", summ["scheduling_monitor"])
    if args.out:
        lpvctrl.write_json_atomic(summ, args.out)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
