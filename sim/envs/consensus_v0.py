"""Consensus-v0: N robots of one registered kind reach consensus over a delayed, lossy, switching
network, as a PettingZoo ``ParallelEnv`` (:func:`parallel_env`), an AEC env (:func:`env`) and a
Gymnasium env for single-agent learners (:func:`gym_env`, ``gymnasium.make("lpvctrl/Consensus-v0")``).

The task is the one ``python -m sim.closedloop`` runs: the robot's scenario
(``Robot.scenario``) in MuJoCo, the sampled neighbour exchange of :mod:`sim.exchange`, the
switching graphs of :func:`sim.closedloop.default_switching`, the scenario's disturbance (a
push, a gust) and the envelope monitor of :mod:`sim.envelope`, driven one control period per
step through :class:`sim.loop.PhysicsLoop`. Agents are ``agent_0 ... agent_{N-1}``.

Observation of agent i (a ``Dict``), only what its distributed controller may use:

    y            (ny,)     its measured output
    rho          (s,)      the scheduling parameters its controller runs on
    messages     (K, m)    the messages of the round in use (sample-and-hold exchange), one row per
                           sender j with P^sigma_ij != 0 (itself included), padded with zeros
    weights      (K,)      P^sigma_ij of each row (the current graph's row i), 0 in the padding
    mask         (K,)      1 for a real row, 0 for padding (the graph switches, K is fixed: the
                           largest row support over the switching family)
    message_age  (1,)      the age of that round at this tick (s), known from its time stamp
    time         (1,)      t (s)

Action of agent i (a ``Box`` of nu + m numbers; ``env.action(command, message)`` builds one):

    [:nu]  command   its actuator command u_i, the LPV input in the robot's units; the box is
                     the robot's limits (``Robot.input_limits``; unbounded when the robot models
                     none). It is not clipped: the actuators saturate as in the physics, and the
                     envelope's ``actuator_demand`` records it
    [nu:]  message   (m,) what it broadcasts at the next tick (m = the certified controller's
                     state size; the certified policy sends its state x_k,i, any policy may send
                     anything, e.g. zeros). Before the first action every message is 0

Reward of agent i after a step: ``-(|x_i|^2 + effort_weight * |u_i|^2)``, x_i its LPV state at
the new tick (the consensus error: every agent goes to x = 0, lambda = 0 being in every graph's
spectrum) and u_i the command it applied. ``infos[agent]``: ``consensus_error`` (|x_i|),
``team_consensus_error`` (sqrt(mean_i |x_i|^2), :func:`sim.metrics.consensus_error`),
``envelope_inside`` (this period inside what the certificate covers), ``envelope_left`` (the
bounds it leaves), ``gamma_certified`` and ``coverage`` (what the certificate covers), ``t``.
An episode is truncated after ``seconds`` (its step limit); it terminates early only if the
physics diverges (``infos[agent]["diverged"]``). Same seed, same run.
"""

from __future__ import annotations

__all__ = ["parallel_env", "env", "gym_env", "certified_policy", "zero_policy", "proportional_policy",
           "local_lqg_policy"]


def parallel_env(robot: str = "unicycle", n_agents: int | None = None, **kwargs):
    """A PettingZoo ``ParallelEnv`` of the consensus task (see the module docstring).

    robot: a registered robot (``sim.robots.names()``); n_agents: N (default: the robot's);
    seconds: episode length (default: the robot's); controller: None (the robot's physical,
    certified controller from the synthesis cache, else the published gains of its plant),
    ``"published"``, a controller JSON path or an ``lpvctrl.Controller``; cache_dir: the
    synthesis cache; control_dt: one step (default 0.01 s); exchange_period (0: the idealised
    continuous exchange), transport, packet_loss, max_losses, jitter: the exchange
    (:func:`sim.exchange.exchange_profile`; default a round every 50 ms with the plant's delay);
    switch_period: how often the graph is redrawn (s); push (N) / gust (m/s): the scenario's
    disturbance; scenario: more keywords for ``Robot.scenario``; effort_weight: the reward's
    weight on |u_i|^2 (default 0.01); render_mode: None or ``"rgb_array"``; render_size (W, H).
    """
    from ._consensus import ConsensusParallelEnv

    return ConsensusParallelEnv(robot=robot, n_agents=n_agents, **kwargs)


def env(robot: str = "unicycle", n_agents: int | None = None, **kwargs):
    """The AEC form of :func:`parallel_env` (PettingZoo's ``parallel_to_aec``)."""
    from pettingzoo.utils import parallel_to_aec

    return parallel_to_aec(parallel_env(robot, n_agents, **kwargs))


def gym_env(robot: str = "unicycle", n_agents: int | None = None, **kwargs):
    """The whole team as one Gymnasium env: the observation is the agents' flattened
    observations concatenated in agent order (``gymnasium.spaces.flatten``), the action the same
    of their actions, the reward the sum of theirs; ``info`` holds the team's figures and
    ``info["agents"]`` the per-agent infos. Keywords as :func:`parallel_env`."""
    from ._consensus import ConsensusGymEnv

    return ConsensusGymEnv(robot=robot, n_agents=n_agents, **kwargs)


def certified_policy(environment):
    """The certified distributed controller as a decentralised policy for ``environment`` (a
    :func:`parallel_env` or a :func:`gym_env`): one controller per agent, each with its own
    state, each seeing only its own observation; it broadcasts its state. Returns a callable
    observations -> actions (dicts per agent for the parallel env, flat arrays for the Gymnasium
    one), with ``reset()``; it resets itself on an observation at t = 0."""
    from ._consensus import CertifiedPolicy, for_env

    return for_env(environment, CertifiedPolicy)


def zero_policy(environment):
    """Baseline: every command 0, every message 0."""
    from ._consensus import ZeroPolicy, for_env

    return for_env(environment, ZeroPolicy)


def local_lqg_policy(environment):
    """Baseline, decentralised: each agent runs a discrete-time LQG of its own plant frozen at the box's
    centre (:func:`sim.envs._consensus.local_lqg`: ZOH over the control period, LQR on its local
    performance output, a Kalman filter on its own y), ignoring its neighbours; messages 0. What one
    gets without the network and without the certificate."""
    from ._consensus import LocalLQGPolicy, for_env

    return for_env(environment, LocalLQGPolicy)


def proportional_policy(environment, gain: float = 1.0):
    """Baseline, naive: each agent drives its own output to zero, u_i = -gain pinv(C B(rho_i)) y_i
    (the plant's C2 and B2 at its rho), ignoring its neighbours; messages 0."""
    from ._consensus import ProportionalPolicy, for_env

    return for_env(environment, ProportionalPolicy, gain=gain)
