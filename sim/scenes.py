"""Robot models and N-agent scenes assembled with ``mujoco.MjSpec`` attach (prefix ``agent{i}/``).

Two robots (MATH §7): ``"unicycle"`` (kinematic unicycle on slide-x/slide-y/hinge-z with velocity
servos, in the obstacle arena) and ``"vtol"`` (planar helicopter on slide-x/slide-z/pitch hinge,
in an airspace with ground and sky). Each agent is attached at a frame of its own; its joints,
actuators, sites and sensors keep their names behind the prefix, e.g. ``agent3/yaw``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

__all__ = ["MODELS_DIR", "ROBOTS", "Scene", "build_scene", "robot_path", "scene_path", "prefix"]

#: The repository's ``models/`` folder (the package is installed editable from the repo).
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"

#: robot name -> (robot file, environment file the agents are attached to)
ROBOTS: dict[str, tuple[str, str]] = {
    "unicycle": ("unicycle/robot.xml", "arena/arena.xml"),
    "vtol": ("vtol/robot.xml", "vtol/airspace.xml"),
}

#: lateral spacing (m) of VTOL agents; they fly side by side in parallel vertical planes
VTOL_SPACING_Y = 18.0
#: VTOL agents per row before a new row starts behind (x) the first
VTOL_ROW = 10
VTOL_SPACING_X = 40.0
#: odd agents fly this far ahead (m), so that graph edges between non-adjacent agents are visible
VTOL_STAGGER_X = 16.0


def _check_robot(robot: str) -> str:
    if robot not in ROBOTS:
        raise ValueError(f"robot: expected one of {sorted(ROBOTS)}, got {robot!r}")
    return robot


def robot_path(robot: str) -> Path:
    """Path of the single-robot MJCF file of ``robot``."""
    return MODELS_DIR / ROBOTS[_check_robot(robot)][0]


def scene_path(robot: str) -> Path:
    """Path of the single-robot ``scene.xml`` of ``robot``."""
    return MODELS_DIR / _check_robot(robot) / "scene.xml"


def prefix(i: int) -> str:
    """Name prefix of agent ``i`` in an assembled scene."""
    return f"agent{i}/"


@dataclass(frozen=True)
class Scene:
    """An assembled N-agent scene.

    robot: robot name; n_agents: N; model, spec: the compiled model and the spec it came from;
    anchors: (N, 3) world position of each agent's attachment frame (joint zero).
    """

    robot: str
    n_agents: int
    model: mujoco.MjModel
    spec: mujoco.MjSpec
    anchors: np.ndarray

    def named_physics(self):
        """A ``dm_control.mujoco.Physics`` of the same scene, for named views such as
        ``physics.named.data.qpos["agent3/yaw"]`` (built from the spec's MJCF; a separate
        MjData, so use it for inspection and tests, not inside the control loop)."""
        from dm_control import mujoco as dm_mujoco

        return dm_mujoco.Physics.from_xml_string(self.spec.to_xml())

    def name(self, i: int, element: str) -> str:
        """Full name of ``element`` (e.g. ``"yaw"``) of agent ``i``."""
        if not 0 <= i < self.n_agents:
            raise IndexError(f"agent: expected 0 <= i < {self.n_agents}, got {i}")
        return prefix(i) + element


def _anchors(robot: str, n: int) -> np.ndarray:
    a = np.zeros((n, 3))
    if robot == "vtol":
        idx = np.arange(n)
        a[:, 1] = (idx % VTOL_ROW - (min(n, VTOL_ROW) - 1) / 2) * VTOL_SPACING_Y
        a[:, 0] = -(idx // VTOL_ROW) * VTOL_SPACING_X + VTOL_STAGGER_X * (idx % 2)
    return a


def build_scene(robot: str, n_agents: int) -> Scene:
    """Assemble ``n_agents`` copies of ``robot`` into its environment.

    Unicycles are attached at the arena origin (so their slide joints read world x, y directly);
    VTOLs at lateral offsets (``VTOL_SPACING_Y``), odd agents ``VTOL_STAGGER_X`` ahead, rows of
    ``VTOL_ROW``. The robot file's
    physics options (timestep, integrator, gravity) are carried over to the scene.
    Keyframes of the single robot are not carried over (their size would not match).
    """
    _check_robot(robot)
    if isinstance(n_agents, bool) or not isinstance(n_agents, (int, np.integer)) or n_agents < 1:
        raise ValueError(f"n_agents: expected an integer >= 1, got {n_agents!r}")
    n_agents = int(n_agents)
    robot_file, env_file = ROBOTS[robot]
    template = mujoco.MjSpec.from_file(str(MODELS_DIR / robot_file))
    for key in list(template.keys):
        template.delete(key)
    parent = mujoco.MjSpec.from_file(str(MODELS_DIR / env_file))
    parent.modelname = f"{robot} x{n_agents}"
    parent.option.timestep = template.option.timestep
    parent.option.integrator = template.option.integrator
    parent.option.gravity = template.option.gravity
    anchors = _anchors(robot, n_agents)
    for i in range(n_agents):
        frame = parent.worldbody.add_frame(name=f"{prefix(i)}mount", pos=anchors[i])
        parent.attach(template.copy(), prefix=prefix(i), frame=frame)
    model = parent.compile()
    anchors.setflags(write=False)
    return Scene(robot=robot, n_agents=n_agents, model=model, spec=parent, anchors=anchors)
