"""The environment classes behind :mod:`sim.envs.consensus_v0` (imports MuJoCo, Gymnasium and
PettingZoo; :mod:`sim.envs.consensus_v0` imports this module only when an env is made)."""

from __future__ import annotations

import copy
import functools
import math
from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

import lpvctrl

from .. import closedloop
from ..closedloop import PhysicsLoop
from ..exchange import exchange_profile
from ..robots import get

__all__ = ["ConsensusParallelEnv", "ConsensusGymEnv", "CertifiedPolicy", "ZeroPolicy", "ProportionalPolicy",
           "for_env", "resolve_controller"]

OBS_KEYS = ("y", "rho", "messages", "weights", "mask", "message_age", "time")


def resolve_controller(robot, controller=None, cache_dir=None):
    """(controller, plant) for ``robot``: None -> the physical, certified controller (synthesis
    cache) when the robot has one, else the published gains of its plant; ``"published"``; a
    controller JSON path; an ``lpvctrl.Controller`` (checked against the robot's plants)."""
    r = get(robot)
    if controller is None:
        if r.physical_plant:
            return closedloop.physical_controller(r, cache_dir=cache_dir)
        return closedloop.load_controller_for(r, None)
    if isinstance(controller, str) and controller == "published":
        return closedloop.load_controller_for(r, None)
    if isinstance(controller, (str, Path)):
        return closedloop.load_controller_for(r, controller)
    if not isinstance(controller, lpvctrl.Controller):
        raise ValueError(f"controller: expected None, 'published', a controller JSON path or an lpvctrl.Controller, "
                         f"got {type(controller).__name__}")
    names = [r.plant] + ([r.physical_plant] if r.physical_plant else [])
    for name in names:
        plant = r.load_plant(name)
        if controller.plant_name == plant.name:
            controller.check_plant(plant)
            return controller, plant
    raise ValueError(f"controller: designed for plant {controller.plant_name!r}, expected one for robot "
                     f"{r.name!r} (plants {names})")


def _positive(name, value):
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name}: expected a positive number, got {value!r}")
    return v


class ConsensusParallelEnv(ParallelEnv):
    """See :mod:`sim.envs.consensus_v0` (the observation, action, reward and info definitions)."""

    metadata = {"name": "lpvctrl_consensus_v0", "render_modes": ["rgb_array"], "render_fps": 100,
                "is_parallelizable": True}

    def __init__(self, robot="unicycle", n_agents=None, seconds=None, controller=None, cache_dir=None,
                 control_dt=0.01, exchange_period=0.05, transport=None, packet_loss=0.0, max_losses=None,
                 jitter=0.0, switch_period=1.0, push=None, gust=None, scenario=None, effort_weight=0.01,
                 render_mode=None, render_size=(640, 480)):
        self.robot = get(robot)
        N = int(self.robot.default("agents") if n_agents is None else n_agents)
        if N < 2:
            raise ValueError(f"n_agents: expected at least 2 agents, got {n_agents!r}")
        self.n_agents = N
        self.seconds = _positive("seconds", self.robot.default("seconds") if seconds is None else seconds)
        self.control_dt = _positive("control_dt", control_dt)
        self.max_steps = int(round(self.seconds / self.control_dt))
        if self.max_steps < 1:
            raise ValueError(f"seconds: expected at least one control period ({self.control_dt} s), got {seconds!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.render_size = tuple(int(v) for v in render_size)
        self.effort_weight = float(effort_weight)
        if not (math.isfinite(self.effort_weight) and self.effort_weight >= 0):
            raise ValueError(f"effort_weight: expected a number >= 0, got {effort_weight!r}")
        self.switch_period = _positive("switch_period", switch_period)
        ep = float(exchange_period)
        if not (math.isfinite(ep) and ep >= 0):
            raise ValueError(f"exchange_period: expected a number of seconds >= 0, got {exchange_period!r}")
        if ep == 0 and (packet_loss or jitter or max_losses):
            raise ValueError("packet_loss/max_losses/jitter: need a sampled exchange (exchange_period > 0)")
        if packet_loss and max_losses is None:
            raise ValueError(f"max_losses: expected a bound on the losses in a row with packet_loss {packet_loss}")
        self._exchange = None if ep == 0 else dict(period=ep, transport=transport, packet_loss=float(packet_loss),
                                                   max_losses=int(max_losses or 0), jitter=float(jitter))
        if self._exchange is not None:  # check the profile's fields now, not at the first reset
            exchange_profile(seed=0, **self._exchange)
        kw = dict(scenario or {})
        if push is not None:
            kw["push_force"] = (0.0, float(push))
        if gust is not None:
            kw["gust_wind"] = (0.0, float(gust))
        self.scenario_kwargs = kw
        self.controller, self.plant = resolve_controller(self.robot, controller, cache_dir)
        self.agents_model = self._scenario()  # one scene for the env's life: reset() rebuilds only the data
        self.patterns = closedloop.pattern_family(self.plant, N)
        self.slots = int(max(np.count_nonzero(P, axis=1).max() for P in self.patterns))
        self.message_dim = self.controller.n
        self.possible_agents = [f"agent_{i}" for i in range(N)]
        self.agents = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        nu, ny, s, K, m = self.agents_model.nu, self.agents_model.ny, self.plant.s, self.slots, self.message_dim
        if (nu, ny) != (self.controller.nu, self.controller.ny):
            raise ValueError(f"controller: expected nu = {nu}, ny = {ny} for robot {self.robot.name!r}, "
                             f"got {self.controller.nu}, {self.controller.ny}")
        lim = self.robot.input_limits(self.agents_model)
        hi = np.full(nu, np.inf) if lim is None else np.asarray(lim, dtype=float).reshape(nu)
        self.input_limits = None if lim is None else hi.copy()
        inf = np.inf
        obs = spaces.Dict({
            "y": spaces.Box(-inf, inf, (ny,), np.float64),
            "rho": spaces.Box(-inf, inf, (s,), np.float64),
            "messages": spaces.Box(-inf, inf, (K, m), np.float64),
            "weights": spaces.Box(-inf, inf, (K,), np.float64),
            "mask": spaces.MultiBinary(K),
            "message_age": spaces.Box(0.0, inf, (1,), np.float64),
            "time": spaces.Box(0.0, inf, (1,), np.float64),
        })
        # one Box (the kind learners take): the command (nu,), then the message (m,)
        act = spaces.Box(np.concatenate([-hi, np.full(m, -inf)]), np.concatenate([hi, np.full(m, inf)]),
                         dtype=np.float64)
        self.state_space = spaces.Box(-inf, inf, (N, self.plant.n), np.float64)
        self._obs_spaces = {a: obs if i == 0 else _copy_space(obs) for i, a in enumerate(self.possible_agents)}
        self._act_spaces = {a: act if i == 0 else _copy_space(act) for i, a in enumerate(self.possible_agents)}
        self.gamma_certified = None if self.controller.gamma is None else float(self.controller.gamma)
        self.loop = None
        self._np_random = None
        self._slot_cache = {}
        self._renderer = None

    # ------------------------------------------------------------------ spaces
    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return self._obs_spaces[agent]

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return self._act_spaces[agent]

    def action(self, command, message=None) -> np.ndarray:
        """An agent's action from its command (nu,) and message (m,) (None: zeros)."""
        nu, m = self.controller.nu, self.message_dim
        c = np.asarray(command, dtype=float).reshape(-1)
        msg = np.zeros(m) if message is None else np.asarray(message, dtype=float).reshape(-1)
        if c.shape != (nu,) or msg.shape != (m,):
            raise ValueError(f"action: expected a command of shape ({nu},) and a message of shape ({m},), "
                             f"got {np.shape(command)} and {np.shape(message)}")
        return np.concatenate([c, msg])

    def split_action(self, action) -> tuple[np.ndarray, np.ndarray]:
        """(command (nu,), message (m,)) of an agent's action."""
        a = np.asarray(action, dtype=float).reshape(-1)
        return a[:self.controller.nu], a[self.controller.nu:]

    def state(self):
        """The team's LPV states x (N, n) at the current tick (``state_space``; not seen by the agents)."""
        if self.loop is None:
            raise RuntimeError("state: expected reset() first")
        return np.array(self._tick.x, dtype=float, copy=True)

    # ------------------------------------------------------------------ episode
    def _scenario(self):
        try:
            return self.robot.scenario(self.n_agents, self.plant, **self.scenario_kwargs)
        except TypeError as exc:  # a disturbance keyword the robot's scenario does not take
            raise ValueError(f"{self.robot.name}: {exc}") from None

    def reset(self, seed=None, options=None):
        """A new episode; seed: an int (the same as ``python -m sim.closedloop --seed``), or None
        (drawn from the env's generator, itself seeded by the last seed given)."""
        if seed is not None:
            self._np_random = np.random.default_rng(seed)
            run_seed = int(seed)
        else:
            if self._np_random is None:
                self._np_random = np.random.default_rng()
            run_seed = int(self._np_random.integers(2 ** 31 - 1))
        prof = None if self._exchange is None else exchange_profile(seed=run_seed, **self._exchange)
        self.loop = PhysicsLoop(self.agents_model, self.plant, self.seconds, self.message_dim, self.controller.nu,
                                control_dt=self.control_dt, switch_period=self.switch_period, rng=run_seed,
                                exchange=prof, controller=self.controller)
        self.coverage = self.loop.coverage
        self.seed_used = run_seed
        self.agents = list(self.possible_agents)
        self._tick = self.loop.sense(np.zeros((self.n_agents, self.message_dim)))
        return self._observations(), self._infos(diverged=False)

    def step(self, actions):
        if self.loop is None or not self.agents:
            raise RuntimeError("step: expected reset() first (the episode has ended)" if self.loop is not None
                               else "step: expected reset() first")
        N, nu, m = self.n_agents, self.controller.nu, self.message_dim
        u = np.zeros((N, nu))
        msg = np.zeros((N, m))
        for a in self.agents:
            if a not in actions:
                raise ValueError(f"actions: expected an action for every live agent, {a!r} has none")
            try:
                act = np.asarray(actions[a], dtype=float)
            except (TypeError, ValueError):
                act = None
            if act is None or act.shape != (nu + m,):
                raise ValueError(f"actions[{a!r}]: expected an array of shape ({nu + m},) (the command ({nu},), then "
                                 f"the message ({m},); env.action(command, message) builds one), got "
                                 f"{np.shape(actions[a]) if act is not None else type(actions[a]).__name__}")
            i = self._index[a]
            u[i], msg[i] = act[:nu], act[nu:]
        bad = [a for a in self.agents
               if not (np.all(np.isfinite(u[self._index[a]])) and np.all(np.isfinite(msg[self._index[a]])))]
        if bad:
            raise ValueError(f"actions: expected finite commands and messages at t = {self._tick.t:.3f} s, got "
                             f"non-finite numbers from {bad}")
        self.loop.act(u)
        self._tick = self.loop.sense(msg)
        diverged = bool(not np.all(np.isfinite(self._tick.x)) or self.loop.warnings())
        e2 = np.sum(self._tick.x ** 2, axis=1)
        rew_all = -(e2 + self.effort_weight * np.sum(u ** 2, axis=1))
        obs = self._observations()
        rewards = {a: float(rew_all[self._index[a]]) for a in self.agents}
        last = self.loop.s == self.loop.steps
        terminations = dict.fromkeys(self.agents, diverged)
        truncations = dict.fromkeys(self.agents, bool(last and not diverged))
        infos = self._infos(diverged)
        if diverged or last:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _slots(self, sigma: int):
        """(index (N, K), weights (N, K), mask (N, K)) of pattern sigma: row i's senders j with
        P_ij != 0 in column order, padded (index 0, weight 0, mask 0)."""
        if sigma not in self._slot_cache:
            P = self.patterns[sigma]
            N, K = self.n_agents, self.slots
            idx, w, mask = np.zeros((N, K), dtype=int), np.zeros((N, K)), np.zeros((N, K), dtype=np.int8)
            for i in range(N):
                cols = np.flatnonzero(P[i])
                idx[i, :cols.size], w[i, :cols.size], mask[i, :cols.size] = cols, P[i, cols], 1
            self._slot_cache[sigma] = (idx, w, mask)
        return self._slot_cache[sigma]

    def _observations(self) -> dict:
        tk = self._tick
        idx, w, mask = self._slots(tk.sigma)
        msgs = np.asarray(tk.received, dtype=float)[idx] * mask[:, :, None]  # (N, K, m), new every call
        y = np.array(tk.y, dtype=float)
        rho = np.array(tk.signals.controller, dtype=float)
        w, mask = w.copy(), mask.copy()
        age = np.full((self.n_agents, 1), max(tk.age - self.control_dt, 0.0))
        t = np.full((self.n_agents, 1), tk.t)
        out = {}
        for a in self.agents:
            i = self._index[a]
            out[a] = {"y": y[i], "rho": rho[i], "messages": msgs[i], "weights": w[i], "mask": mask[i],
                      "message_age": age[i], "time": t[i]}
        return out

    def _infos(self, diverged: bool) -> dict:
        tk = self._tick
        e = np.sqrt(np.sum(tk.x ** 2, axis=1))
        team = float(np.sqrt(np.mean(e ** 2)))
        names = self.loop.monitor.names
        left = [names[k] for k in np.flatnonzero(tk.violations)]
        cov = copy.deepcopy(self.coverage)  # new data on every call (shared by this step's agents)
        return {a: {"consensus_error": float(e[self._index[a]]), "team_consensus_error": team,
                    "envelope_inside": bool(tk.inside), "envelope_left": list(left),
                    "gamma_certified": self.gamma_certified, "coverage": cov, "t": float(tk.t),
                    "diverged": diverged}
                for a in self.agents}

    def trajectory(self):
        """The episode so far as a :class:`sim.loop.Trajectory` (envelope included)."""
        if self.loop is None:
            raise RuntimeError("trajectory: expected reset() first")
        return self.loop.trajectory()

    # ------------------------------------------------------------------ rendering
    def render(self):
        """rgb_array: the current tick through :class:`sim.render.FrameMaker` (the videos' 3D view
        with its overlay: graph edges, trails, the certified gamma, what it covers and whether the
        run is inside), (H, W, 3) uint8; None without a render_mode."""
        if self.render_mode is None:
            gymnasium.logger.warn("render: called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        if self.loop is None:
            raise RuntimeError("render: expected reset() first")
        from ..render import FrameMaker, _make_renderer

        traj = self.loop.trajectory()
        model = self.agents_model.model
        kw = dict(size=self.render_size, panel=False, controller=self.controller, plant=self.plant)
        if self._renderer is None:  # one OpenGL context for the env's life, sized for N agents' edges and trails
            geoms = FrameMaker(traj, model, **kw).max_geom
            self._renderer = _make_renderer(model, self.render_size[0], self.render_size[1], geoms)
        fm = FrameMaker(traj, model, renderer=self._renderer, **kw)
        with fm:
            return fm.view3d(traj.t.size - 1)

    def close(self):
        """Free the renderer (if any) and the episode."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.loop = None


def _copy_space(space):
    return copy.deepcopy(space)


class ConsensusGymEnv(gymnasium.Env):
    """The whole team as one Gymnasium env (see :func:`sim.envs.consensus_v0.gym_env`)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, **kwargs):
        self.parallel = ConsensusParallelEnv(**kwargs)
        p = self.parallel
        self.render_mode = p.render_mode
        self.agent_names = list(p.possible_agents)
        self._obs_space = [p.observation_space(a) for a in self.agent_names]
        self._act_space = [p.action_space(a) for a in self.agent_names]
        self.observation_space = _concat_box([spaces.flatten_space(s) for s in self._obs_space])
        self.action_space = _concat_box([spaces.flatten_space(s) for s in self._act_space])
        self._act_sizes = [spaces.flatdim(s) for s in self._act_space]

    def _flat_obs(self, obs):
        return np.concatenate([spaces.flatten(s, obs[a]) for s, a in zip(self._obs_space, self.agent_names)]
                              ).astype(np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is None:  # the parallel env's seed drawn from gymnasium's generator
            seed = int(self.np_random.integers(2 ** 31 - 1))
        obs, infos = self.parallel.reset(seed=seed, options=options)
        return self._flat_obs(obs), self._team_info(infos)

    def step(self, action):
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.size != sum(self._act_sizes):
            raise ValueError(f"action: expected {sum(self._act_sizes)} numbers (the agents' actions concatenated), "
                             f"got shape {np.shape(action)}")
        parts = np.split(a, np.cumsum(self._act_sizes)[:-1])
        actions = {n: spaces.unflatten(s, v) for n, s, v in zip(self.agent_names, self._act_space, parts)}
        obs, rew, term, trunc, infos = self.parallel.step(actions)
        return (self._flat_obs(obs), float(sum(rew.values())), bool(any(term.values())), bool(any(trunc.values())),
                self._team_info(infos))

    def _team_info(self, infos):
        first = infos[self.agent_names[0]]
        return {"team_consensus_error": first["team_consensus_error"], "envelope_inside": first["envelope_inside"],
                "envelope_left": first["envelope_left"], "gamma_certified": first["gamma_certified"],
                "coverage": first["coverage"], "t": first["t"], "diverged": first["diverged"],
                "agents": infos}

    def unflatten_observation(self, obs):
        """The flat observation as the parallel env's {agent: Dict observation}."""
        sizes = [spaces.flatdim(s) for s in self._obs_space]
        parts = np.split(np.asarray(obs, dtype=float), np.cumsum(sizes)[:-1])
        return {n: spaces.unflatten(s, v) for n, s, v in zip(self.agent_names, self._obs_space, parts)}

    def flatten_action(self, actions):
        """{agent: action} as the flat action (the agents' actions concatenated in agent order)."""
        return np.concatenate([spaces.flatten(s, actions[n]) for n, s in zip(self.agent_names, self._act_space)])

    def trajectory(self):
        return self.parallel.trajectory()

    def render(self):
        return self.parallel.render()

    def close(self):
        self.parallel.close()


def _concat_box(boxes):
    return spaces.Box(np.concatenate([b.low for b in boxes]), np.concatenate([b.high for b in boxes]),
                      dtype=np.float64)


# ====================================================================== policies
class _TeamPolicy:
    """Per-agent policies (each sees only its own observation); call with {agent: obs}."""

    def __init__(self, env):
        self.env = env
        self.agent_names = list(env.possible_agents)
        self.members = {a: self.member(env, a) for a in self.agent_names}

    def member(self, env, agent):
        raise NotImplementedError

    def reset(self):
        for m in self.members.values():
            m.reset()

    def __call__(self, observations):
        return {a: self.members[a].act(o) for a, o in observations.items()}


class _CertifiedAgent:
    """One agent's certified controller (12)-(14): its own state x_k,i; from its observation
    u_i = Ca x_k,i + Cb nb_i + Da y_i and x_k,i advanced over one period (RK4, neighbour term and
    y held), nb_i = sum_j P^sigma_ij x_k,j(t - age) from the received messages."""

    def __init__(self, controller, control_dt):
        self.ctrl, self.dt = controller, float(control_dt)
        self._rho = None
        self.reset()

    def reset(self):
        self.xk = np.zeros(self.ctrl.n)

    def act(self, obs):
        if float(obs["time"][0]) == 0.0:
            self.reset()
        rho = np.asarray(obs["rho"], dtype=float)
        if self._rho is None or not np.array_equal(rho, self._rho):  # the gains at rho (kept while rho holds)
            self._g, self._rho = self.ctrl.at(rho), rho.copy()
        g = self._g
        mask = np.asarray(obs["mask"], dtype=bool)
        nb = np.asarray(obs["weights"])[mask] @ np.asarray(obs["messages"])[mask]
        y = np.asarray(obs["y"], dtype=float)
        xk = self.xk
        u = g["Ca"] @ xk + g["Cb"] @ nb + g["Da"] @ y
        f = g["Mb"] @ nb + g["Ba"] @ y
        Ma, h = g["Ma"], self.dt
        k1 = Ma @ xk + f
        k2 = Ma @ (xk + 0.5 * h * k1) + f
        k3 = Ma @ (xk + 0.5 * h * k2) + f
        k4 = Ma @ (xk + h * k3) + f
        self.xk = xk + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)  # as sim.closedloop's RK4 of the same step
        return np.concatenate([u, self.xk])


class CertifiedPolicy(_TeamPolicy):
    """The certified distributed controller, one :class:`_CertifiedAgent` per agent."""

    def member(self, env, agent):
        return _CertifiedAgent(env.controller, env.control_dt)


class _ZeroAgent:
    def __init__(self, nu, m):
        self.nu, self.m = nu, m

    def reset(self):
        pass

    def act(self, obs):
        return np.zeros(self.nu + self.m)


class ZeroPolicy(_TeamPolicy):
    def member(self, env, agent):
        return _ZeroAgent(env.controller.nu, env.message_dim)


class _ProportionalAgent(_ZeroAgent):
    def __init__(self, plant, nu, m, gain):
        super().__init__(nu, m)
        self.plant, self.gain = plant, float(gain)

    def act(self, obs):
        rho = np.asarray(obs["rho"], dtype=float)
        CB = self.plant.part("C_a21", rho) @ self.plant.part("B_a2", rho)
        u = -self.gain * np.linalg.pinv(CB) @ np.asarray(obs["y"], dtype=float)
        return np.concatenate([u, np.zeros(self.m)])


def local_lqg(plant, dt: float, rho=None) -> dict:
    """A discrete-time LQG controller of one agent's own plant, frozen at ``rho`` (default: the box's
    centre), that ignores its neighbours: the plant held over ``dt`` (ZOH of A_a1, B_a1, B_a2), LQR on
    its local performance output z = C_a11 x + D_a12 u (summed over the periods, times dt), a Kalman
    filter on y = C_a21 x with the disturbance entering through B_a1 (unit intensity) and measurement
    noise 1e-4 (a small regularisation 1e-6 dt on both, so every mode is weighed). Returns {"K", "M",
    "Ad", "Bd", "C"}: u_k = -K x_k|k, x_k|k = x_k|k-1 + M (y_k - C x_k|k-1), x_k+1|k = Ad x_k|k + Bd u_k.
    """
    from scipy.linalg import expm, solve_discrete_are

    from ..lpvfit import zoh_integral

    box = plant.box
    rho = (box.lower + box.upper) / 2.0 if rho is None else np.asarray(rho, dtype=float)
    A, B1, B2 = plant.part("A_a1", rho), plant.part("B_a1", rho), plant.part("B_a2", rho)
    C1, D12, C2 = plant.part("C_a11", rho), plant.part("D_a12", rho), plant.part("C_a21", rho)
    n, nu = A.shape[0], B2.shape[1]
    G = zoh_integral(A, dt)  # int_0^dt e^{A s} ds: the held inputs' map
    Ad, Bw, Bd = expm(A * dt), G @ B1, G @ B2
    eps = 1e-6 * dt
    Q, R, N = C1.T @ C1 * dt + eps * np.eye(n), D12.T @ D12 * dt + eps * np.eye(nu), C1.T @ D12 * dt
    X = solve_discrete_are(Ad, Bd, Q, R, s=N)
    K = np.linalg.solve(R + Bd.T @ X @ Bd, Bd.T @ X @ Ad + N.T)
    W, V = Bw @ Bw.T / dt + eps * np.eye(n), 1e-4 * np.eye(C2.shape[0])
    P = solve_discrete_are(Ad.T, C2.T, W, V)
    M = P @ C2.T @ np.linalg.inv(C2 @ P @ C2.T + V)
    return {"K": K, "M": M, "Ad": Ad, "Bd": Bd, "C": C2}


class _LocalLQGAgent(_ZeroAgent):
    def __init__(self, gains, nu, m):
        super().__init__(nu, m)
        self.g = gains
        self.reset()

    def reset(self):
        self.xh = np.zeros(self.g["Ad"].shape[0])  # the prior estimate x_k|k-1

    def act(self, obs):
        if float(obs["time"][0]) == 0.0:
            self.reset()
        g = self.g
        y = np.asarray(obs["y"], dtype=float)
        xf = self.xh + g["M"] @ (y - g["C"] @ self.xh)
        u = -g["K"] @ xf
        self.xh = g["Ad"] @ xf + g["Bd"] @ u
        return np.concatenate([u, np.zeros(self.m)])


class LocalLQGPolicy(_TeamPolicy):
    """Each agent's own discrete-time LQG (:func:`local_lqg`), designed once for the team."""

    def __init__(self, env):
        self.gains = local_lqg(env.plant, env.control_dt)
        super().__init__(env)

    def member(self, env, agent):
        return _LocalLQGAgent(self.gains, env.controller.nu, env.message_dim)


class ProportionalPolicy(_TeamPolicy):
    def __init__(self, env, gain=1.0):
        self.gain = gain
        super().__init__(env)

    def member(self, env, agent):
        return _ProportionalAgent(env.plant, env.controller.nu, env.message_dim, self.gain)


class _FlatPolicy:
    """A team policy on the Gymnasium env's flat observations and actions."""

    def __init__(self, gym_env, team):
        self.gym_env, self.team = gym_env, team

    def reset(self):
        self.team.reset()

    def __call__(self, obs):
        return self.gym_env.flatten_action(self.team(self.gym_env.unflatten_observation(obs)))


def for_env(environment, cls, **kw):
    """``cls(parallel_env, **kw)`` for a parallel env, wrapped for flat arrays for a Gymnasium one."""
    base = getattr(environment, "unwrapped", environment)
    if isinstance(base, ConsensusGymEnv):
        return _FlatPolicy(base, cls(base.parallel, **kw))
    if isinstance(base, ConsensusParallelEnv):
        return cls(base, **kw)
    raise ValueError(f"environment: expected a sim.envs.consensus_v0 env (parallel_env or gym_env), "
                     f"got {type(environment).__name__}")
