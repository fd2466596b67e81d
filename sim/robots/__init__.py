"""The robot registry, in the manner of dm_control's suite: one robot = one module here + one
model folder under ``models/`` + one plant file known to ``lpvctrl.load_plant``.

sim/ has three floors. The **engine floor** (:mod:`sim.loop`, :mod:`sim.lpvfit`,
:mod:`sim.view`, :mod:`sim.scenes`, :mod:`sim.exchange`, :mod:`sim.envelope`,
:mod:`sim.metrics`, :mod:`sim.panel`, :mod:`sim.recording`) names no robot and imports neither
this registry nor any robot: it is handed :class:`Robot` objects. The **robots**
(``sim/robots/<name>.py``) import only the floor's public names and the registry's base
(:mod:`sim.robots.base`: :class:`Robot`, :func:`register`), never this package (which imports
them) nor an entry point. The **entry points** (``sim.closedloop``, ``sim.render``,
``sim.fidelity``, ``sim.compare``, ``sim.demo``, ``sim.campaign``, ``sim.envs``) resolve a
robot's name once, with :func:`get`, and hand the :class:`Robot` down; the run's scene
(``Scene.robot``) and its ``Trajectory`` (``Trajectory.robot``, ``Trajectory.scene``) carry it.
``tests/test_layout.py`` keeps this order.

What a robot module ``sim/robots/<name>.py`` must provide
---------------------------------------------------------
A subclass of :class:`Robot` (from ``sim.robots.base``) with the class attributes (each
declared on :class:`Robot` with its default; a robot sets no attribute the base does not declare)

    name          registry key and CLI argument, e.g. ``"diffdrive"``
    plant         plant name or file for ``lpvctrl.load_plant`` (``"unicycle"``, ``"vtol"``)
    physical_plant  optional: the plant file its physical controller is designed for; its
                  ``[design]`` table holds the design options (delay rate, mismatch, ...)
    scenario_axes scenario keywords a campaign may sweep (default none)
    robot_file    single-robot MJCF, relative to ``models/`` (attached once per agent)
    env_file      environment MJCF, relative to ``models/``, that the agents are attached to
    model_dir     folder under ``models/`` holding ``scene.xml`` (default: ``name``)
    defaults      CLI defaults: {"agents": N, "seconds": T, "render_seconds": T,
                  "compare_seconds": T, "demo_cases": [(N, T), ...], "video": "file stem",
                  "video_gain": K (the demo video's visual gain, default 1)}
    render_lift, render_edge_width   z offset (m) and width of the graph edges in videos
    far_view_geoms  optional: the geoms a formation of more than sim.scenes.FAR_VIEW_AGENTS agents
                  keeps (visual only; default None: all of them)
    actuators_modelled  whether its physical plant and rig model the actuators (default True)
    stress        optional: the demo's stress scenario (scenario keywords that leave the envelope)
    compare_physical  whether ``sim.compare`` runs the physical controller (default False)

and the methods (the ones marked * have no default)

    anchors(n) -> (n, 3)                 world position of agent i's attachment frame
    interface(model, n_agents, plant, **kw)  the LPV interface of N agents in a compiled scene
                                         (state / inputs / scheduling maps; used by the scenario,
                                         the fidelity rig and tests)
  * scenario(n_agents, plant, **kw)      the population the closed loop drives: an instance of
                                         :class:`sim.loop.Agents` (reset / measure /
                                         scheduling / actuate / physics_substep / after_control /
                                         positions / events / monitor) on a scene it
                                         builds with ``sim.scenes.build_scene(robot, n)``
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
    render_view(model, traj, gain)       the video's view (sim.view.RobotView: camera, displayed
                                         pose, extra geometry such as gust arrows, on-screen notes;
                                         default: camera/follow and the recorded pose)

and it registers one instance at import: ``ROBOT = register(MyRobot())`` (its scenarios and rigs
build their scenes of ``ROBOT``). Then add one line to the import list at the bottom of this
file. Its plants come from :meth:`Robot.plants` (each file read once per process). Wheeled robots that use the hand-point LPV model of the
unicycle (MATH §7.1) can reuse :mod:`sim.robots.unicycle`'s pieces: ``orbit_slots``,
``hand_state`` / ``hand_feedforward`` (the hand-point state map), ``HandPointOrbit`` (the
orbit scenario, parameterised by an interface factory), ``push_w`` (a push force as the
LPV disturbance), ``orbit_camera``, ``hand_point_plot`` (the fidelity panels) and
:class:`sim.loop.SchedulingMonitor`. The generic fidelity helpers (finite differences,
zero-order-hold integrals, the input sequence, error norms) are :mod:`sim.lpvfit`'s; the
video's default view and line drawing :mod:`sim.view`'s (``RobotView``, ``add_line``).
"""

from __future__ import annotations

from .base import (  # noqa: F401 - the registry's names
    ROBOTS, Robot, coverage_mismatch, get, interface_mismatch, names, range_mismatch, register)

__all__ = ["Robot", "ROBOTS", "register", "get", "names"]

# one line per robot: importing the module registers it
from . import unicycle  # noqa: E402,F401
from . import vtol  # noqa: E402,F401
from . import diffdrive  # noqa: E402,F401
