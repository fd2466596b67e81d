"""The robot registry, in the manner of dm_control's suite: one robot = one module here + one
model folder under ``models/`` + one plant file known to ``lpvctrl.load_plant``.

Every generic module (``sim.scenes``, ``sim.closedloop``, ``sim.fidelity``, ``sim.render``,
``sim.compare``, ``sim.demo``) reaches a robot only through :func:`get` and the :class:`Robot`
methods below; none of them names a robot.

What a robot module ``sim/robots/<name>.py`` must provide
---------------------------------------------------------
A subclass of :class:`Robot` with the class attributes

    name          registry key and CLI argument, e.g. ``"diffdrive"``
    plant         plant name or file for ``lpvctrl.load_plant`` (``"unicycle"``, ``"vtol"``)
    robot_file    single-robot MJCF, relative to ``models/`` (attached once per agent)
    env_file      environment MJCF, relative to ``models/``, that the agents are attached to
    model_dir     folder under ``models/`` holding ``scene.xml`` (default: ``name``)
    defaults      CLI defaults: {"agents": N, "seconds": T, "render_seconds": T,
                  "compare_seconds": T, "demo_cases": [(N, T), ...], "video": "file stem",
                  "video_gain": K (the demo video's visual gain, default 1)}
    render_lift, render_edge_width   z offset (m) and width of the graph edges in videos

and the methods (the ones marked * have no default)

    anchors(n) -> (n, 3)                 world position of agent i's attachment frame
    interface(model, n_agents, plant, **kw)  the LPV interface of N agents in a compiled scene
                                         (state / inputs / scheduling maps; used by the scenario,
                                         the fidelity rig and tests)
  * scenario(n_agents, plant, **kw)      the population the closed loop drives: an instance of
                                         :class:`sim.closedloop.Agents` (reset / measure /
                                         scheduling / actuate / physics_substep / after_control /
                                         positions / events / monitor)
  * disturbance_start(events) -> float   when the scenario's disturbance starts (s)
    input_limits(agents) -> (nu,) | None  |u_k| limits of the LPV input u in its own units for a
                                         built scenario (the bounds of ``sim.envs``' action
                                         boxes; default None: no limit modelled)
    compare_kwargs() -> dict             scenario keywords for the physics-vs-network comparison
  * network_inputs(traj, model, plant)   (lpvctrl.signals.Schedule, w(t) -> (N, nw) or None):
                                         what the network simulator needs to replay ``traj``
  * fidelity_report(plant, quick)        {"linearisation": [...], "trajectory": [...],
                                         "summary": {..., "meets_target": bool}}
  * fidelity_plot(rep, ax_lin, ax_traj)  draw the two fidelity panels
  * camera(traj) -> mujoco.MjvCamera     the video camera
    follow(cam, positions)               per-frame camera update (default: fixed camera)
    render_view(model, traj, gain)       the video's view (sim.render.RobotView: camera, displayed
                                         pose, extra geometry such as gust arrows, on-screen notes;
                                         default: camera/follow and the recorded pose)

and it registers one instance at import: ``register(MyRobot())``. Then add one line to the
import list at the bottom of this file. Wheeled robots that use the hand-point LPV model of the
unicycle (MATH §7.1) can reuse :mod:`sim.robots.unicycle`'s pieces: ``orbit_slots``,
``hand_state`` / ``hand_feedforward`` (the hand-point state map), ``HandPointOrbit`` (the
orbit scenario, parameterised by an interface factory), ``push_w`` (a push force as the
LPV disturbance), ``orbit_camera``, ``hand_point_plot`` (the fidelity panels) and
:class:`sim.closedloop.SchedulingMonitor`. Generic fidelity helpers (finite differences,
zero-order-hold integrals, the input sequence) are in :mod:`sim.fidelity`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Robot", "ROBOTS", "register", "get", "names"]


class Robot:
    """One robot's interface to the generic pipeline (see the module docstring)."""

    name: str = ""
    plant: str = ""
    robot_file: str = ""
    env_file: str = ""
    model_dir: str | None = None
    defaults: dict = {"agents": 5, "seconds": 12.0, "render_seconds": 12.0, "compare_seconds": 10.0,
                      "demo_cases": [(5, 12.0)], "video": None, "video_gain": 1.0}
    render_lift: float = 0.0
    render_edge_width: float = 0.35

    # ------------------------------------------------------------- scene
    def anchors(self, n: int) -> np.ndarray:
        """(n, 3) attachment positions; default all at the origin."""
        return np.zeros((n, 3))

    def interface(self, model, n_agents: int, plant=None, **kw):
        """The robot's LPV interface for ``n_agents`` agents of a compiled scene ``model``."""
        raise NotImplementedError(f"robot {self.name!r}: interface() not implemented")

    # ------------------------------------------------------------- closed loop
    def scenario(self, n_agents: int, plant, **kw):
        raise NotImplementedError(f"robot {self.name!r}: scenario() not implemented")

    def disturbance_start(self, events: dict) -> float:
        raise NotImplementedError(f"robot {self.name!r}: disturbance_start() not implemented")

    def input_limits(self, agents):
        """(nu,) limits |u_k| of the LPV input u (its own units) in the scenario ``agents``, or
        None when the robot models none (default)."""
        return None

    def default(self, key: str):
        """A CLI default (the class's ``defaults`` over the base's)."""
        d = dict(Robot.defaults)
        d.update(self.defaults)
        return d[key]

    # ------------------------------------------------------------- network twin
    def compare_kwargs(self) -> dict:
        return {}

    def network_inputs(self, traj, model, plant):
        raise NotImplementedError(f"robot {self.name!r}: network_inputs() not implemented")

    # ------------------------------------------------------------- fidelity
    def fidelity_report(self, plant, quick: bool = False) -> dict:
        raise NotImplementedError(f"robot {self.name!r}: fidelity_report() not implemented")

    def fidelity_plot(self, rep: dict, ax_lin, ax_traj) -> None:
        raise NotImplementedError(f"robot {self.name!r}: fidelity_plot() not implemented")

    # ------------------------------------------------------------- rendering
    def camera(self, traj):
        raise NotImplementedError(f"robot {self.name!r}: camera() not implemented")

    def follow(self, cam, positions: np.ndarray) -> None:
        """Per-frame camera update from the agents' positions (N, 3); default: none."""

    def render_view(self, model, traj, gain: float = 1.0):
        """The video's view of ``traj`` on ``model``: a :class:`sim.render.RobotView` (camera,
        displayed pose, extra geometry and notes per frame). Default: :meth:`camera` and
        :meth:`follow`, the recorded pose, no visual gain (``gain`` other than 1 is an error)."""
        from ..render import RobotView

        return RobotView(self, model, traj, gain)

    def __repr__(self) -> str:
        return f"<robot {self.name!r}: plant {self.plant!r}, {self.robot_file}>"


#: name -> Robot, filled by the robot modules at import
ROBOTS: dict[str, Robot] = {}


def register(robot: Robot) -> Robot:
    """Add ``robot`` to the registry (its ``name`` must be new and non-empty); returns it."""
    if not isinstance(robot, Robot):
        raise TypeError(f"register: expected a sim.robots.Robot instance, got {type(robot).__name__}")
    if not robot.name or not robot.plant or not robot.robot_file or not robot.env_file:
        raise ValueError(f"register: robot {robot.name!r} must set name, plant, robot_file and env_file")
    if robot.name in ROBOTS and type(ROBOTS[robot.name]) is not type(robot):
        raise ValueError(f"register: robot name {robot.name!r} is already registered")
    ROBOTS[robot.name] = robot
    return robot


def names() -> list[str]:
    """Registered robot names, sorted."""
    return sorted(ROBOTS)


def get(name) -> Robot:
    """The registered robot ``name`` (a Robot passes through); ValueError listing the names."""
    if isinstance(name, Robot):
        return name
    try:
        return ROBOTS[name]
    except (KeyError, TypeError):
        raise ValueError(f"robot: expected one of {names()}, got {name!r}") from None


# one line per robot: importing the module registers it
from . import unicycle  # noqa: E402,F401
from . import vtol  # noqa: E402,F401
from . import diffdrive  # noqa: E402,F401
