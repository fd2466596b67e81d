"""N-agent scenes assembled with ``mujoco.MjSpec`` attach (prefix ``agent{i}/``, in groups of about sqrt(N)).

A robot (a ``sim.robots.Robot``, resolved from its name by the caller: this floor module names
no robot and does not import the registry) names its single-robot file and the environment its
agents are attached to, and where each agent's frame sits (``Robot.anchors``). Each agent is
attached at a frame of its own; its joints, actuators, sites and sensors keep their names behind
the prefix, e.g. ``agent3/yaw``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

__all__ = ["MODELS_DIR", "FAR_VIEW_AGENTS", "Scene", "build_scene", "robot_path", "scene_path", "prefix"]

#: The repository's ``models/`` folder.
MODELS_DIR = Path(__file__).resolve().parents[1] / "models"

#: formations of more than this many agents keep only their robot's ``far_view_geoms`` (seen from
#: far enough to hold them all, a robot is a few pixels: the videos draw such formations with their
#: graph's edges and no trails, ``sim.render.TRAIL_MAX_AGENTS``); MuJoCo computes every geom's pose at
#: every force evaluation, so the rest would only cost physics time
FAR_VIEW_AGENTS = 64


def _robot(robot):
    """``robot`` itself when it is a robot (it has the files a scene is built from); a name is refused."""
    if isinstance(robot, str) or not all(hasattr(robot, k) for k in ("name", "robot_file", "env_file", "anchors")):
        raise TypeError(f"robot: expected a sim.robots.Robot (resolve a name with sim.robots.get), "
                        f"got {robot!r}")
    return robot


def robot_path(robot) -> Path:
    """Path of the single-robot MJCF file of ``robot``."""
    return MODELS_DIR / _robot(robot).robot_file


def scene_path(robot) -> Path:
    """Path of the single-robot ``scene.xml`` of ``robot``."""
    r = _robot(robot)
    return MODELS_DIR / (r.model_dir or r.name) / "scene.xml"


def prefix(i: int) -> str:
    """Name prefix of agent ``i`` in an assembled scene."""
    return f"agent{i}/"


@dataclass(frozen=True)
class Scene:
    """An assembled N-agent scene.

    robot: the ``sim.robots.Robot``; n_agents: N; model, spec: the compiled model and the spec it
    came from;
    anchors: (N, 3) world position of each agent's attachment frame (joint zero).
    """

    robot: object  # a sim.robots.Robot (not imported here: the floor does not import the registry)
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


def _far_view(template: mujoco.MjSpec, keep, robot_name: str) -> None:
    """Delete the template's geoms not named in ``keep``, after checking that none of them can
    touch anything (contype = conaffinity = 0) and that the robot's masses and inertias are those
    of the full template (each body's inertia given by its ``inertial``, not by its geoms)."""
    keep = set(keep)
    names = {g.name for g in template.geoms}
    missing = sorted(keep - names)
    if missing:
        raise ValueError(f"robot {robot_name!r}: far_view_geoms names geoms {missing} the robot file does not have")
    drop = [g for g in template.geoms if g.name not in keep]
    full = template.compile()
    for g in drop:
        if g.contype or g.conaffinity:
            raise ValueError(f"robot {robot_name!r}: far_view_geoms leaves out geom {g.name!r}, which can collide")
        template.delete(g)
    thin = template.compile()
    for field in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "dof_M0"):
        if not np.array_equal(getattr(full, field), getattr(thin, field)):
            raise ValueError(f"robot {robot_name!r}: far_view_geoms changes the robot's {field} (a body's inertia "
                             "comes from the geoms left out: give it an <inertial>)")


#: the fields of MjSpec.option (MjOption's, and the o_* overrides)
_OPTION_FIELDS = tuple(k for k in dir(mujoco.MjSpec().option) if not k.startswith("_"))


def _group_prefixes(n: int) -> list[tuple[str, list[tuple[int, str]]]]:
    """Agents 0..n-1 in groups of 10^d (10^d about sqrt(n), d >= 1): [(outer, [(i, inner), ...]), ...] with
    outer + inner == prefix(i) for every agent: group k >= 1 holds the agents k 10^d + j, outer
    "agent<k>", inner the d digits of j and "/"; group 0 outer "agent", inner "<j>/"."""
    d = max(1, int(round(math.log10(max(n, 1)) / 2)))
    size = 10 ** d
    groups = []
    for k in range(0, (n - 1) // size + 1):
        members = range(k * size, min(n, (k + 1) * size))
        if k == 0:
            groups.append(("agent", [(i, f"{i}/") for i in members]))
        else:
            groups.append((f"agent{k}", [(i, f"{i - k * size:0{d}d}/") for i in members]))
    return groups


def _attach_agents(parent: mujoco.MjSpec, template: mujoco.MjSpec, anchors: np.ndarray) -> None:
    """Attach one copy of ``template`` per anchor to ``parent``, agent i's names prefixed with
    ``prefix(i)`` and its root placed at ``anchors[i]``. MjSpec.attach costs time in the size of
    the spec attached to, so attaching N robots one by one to the scene is quadratic (12 s for
    1000 unicycles): here they are attached in groups of about sqrt(N) to a small spec each, and
    the groups to the scene, the group's prefix and the agent's adding up to ``prefix(i)`` (the
    same model: every name, index and number equal; tests/test_scene_assembly.py)."""
    for outer, members in _group_prefixes(anchors.shape[0]):
        group = mujoco.MjSpec()
        for key in _OPTION_FIELDS:  # the scene's options: attaching a spec whose options differ warns
            setattr(group.option, key, getattr(parent.option, key))
        for i, inner in members:
            frame = group.worldbody.add_frame(name=f"{inner}mount", pos=anchors[i])
            group.attach(template.copy(), prefix=inner, frame=frame)
        parent.attach(group, prefix=outer, frame=parent.worldbody.add_frame(pos=[0.0, 0.0, 0.0]))


#: what build_scene always takes from the robot file (its physics)
_ALWAYS_CARRIED = ("timestep", "integrator", "gravity")


def _option_attributes(path: Path) -> tuple[dict, bool]:
    """({attribute: text} of the file's top-level ``<option>`` elements, whether one has a ``<flag>``)."""
    import xml.etree.ElementTree as ET

    attrs, flag = {}, False
    for el in ET.parse(path).getroot().findall("option"):
        attrs.update(el.attrib)
        flag = flag or el.find("flag") is not None
    return attrs, flag


def _carried_options(r) -> tuple[str, ...]:
    """The MjSpec.option fields the scene takes from robot ``r``'s file: :data:`_ALWAYS_CARRIED` and
    every other option attribute the file sets. ValueError for an attribute the environment file
    sets to another value, for one MjSpec has no field for, and for a ``<flag>`` in the robot file."""
    robot_path, env_path = MODELS_DIR / r.robot_file, MODELS_DIR / r.env_file
    mine, flag = _option_attributes(robot_path)
    if flag:
        raise ValueError(f"robot {r.name!r}: {r.robot_file} sets <option><flag>, which a scene does not carry over "
                         f"from a robot file: set it in the environment file {r.env_file}")
    theirs, _ = _option_attributes(env_path)
    out = list(_ALWAYS_CARRIED)
    for key, text in mine.items():
        if key in out:
            continue
        if key not in _OPTION_FIELDS:
            raise ValueError(f"robot {r.name!r}: {r.robot_file} sets <option {key}=...>, which the scene cannot carry "
                             f"over (expected one of MjSpec.option's fields: {', '.join(_OPTION_FIELDS)})")
        if key in theirs and theirs[key].split() != text.split():
            raise ValueError(f"robot {r.name!r}: <option {key}>: the robot file {r.robot_file} says {text!r}, the "
                             f"environment file {r.env_file} {theirs[key]!r}: expected one value")
        out.append(key)
    return tuple(out)


def build_scene(robot, n_agents: int, far_view: bool | None = None) -> Scene:
    """Assemble ``n_agents`` copies of ``robot`` (a ``sim.robots.Robot``) into its environment, agent i
    attached at ``Robot.anchors(n)[i]``. The robot file's physics options are carried over to the
    scene: timestep, integrator and gravity always, and every other ``<option>`` attribute the robot
    file sets (:func:`_carried_options`: one the environment file sets otherwise is an error, as is a
    ``<flag>``, which the scene would not carry). Keyframes of the single robot are not carried over
    (their size would not match).

    far_view: keep only the robot's ``far_view_geoms`` (visual geoms: the same masses, inertias and
    physics, checked); None (default): for more than :data:`FAR_VIEW_AGENTS` agents, when the
    robot names them.
    """
    r = _robot(robot)
    if isinstance(n_agents, bool) or not isinstance(n_agents, (int, np.integer)) or n_agents < 1:
        raise ValueError(f"n_agents: expected an integer >= 1, got {n_agents!r}")
    n_agents = int(n_agents)
    template = mujoco.MjSpec.from_file(str(MODELS_DIR / r.robot_file))
    for key in list(template.keys):
        template.delete(key)
    keep = getattr(r, "far_view_geoms", None)
    if far_view is None:
        far_view = keep is not None and n_agents > FAR_VIEW_AGENTS
    if far_view:
        if keep is None:
            raise ValueError(f"far_view: robot {r.name!r} names no far_view_geoms")
        _far_view(template, keep, r.name)
    parent = mujoco.MjSpec.from_file(str(MODELS_DIR / r.env_file))
    parent.modelname = f"{r.name} x{n_agents}"
    for key in _carried_options(r):
        setattr(parent.option, key, getattr(template.option, key))
    anchors = np.array(r.anchors(n_agents), dtype=float).reshape(n_agents, 3)
    _attach_agents(parent, template, anchors)
    model = parent.compile()
    anchors.setflags(write=False)
    return Scene(robot=r, n_agents=n_agents, model=model, spec=parent, anchors=anchors)
