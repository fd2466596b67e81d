"""A scene of N robots is assembled in groups of about sqrt(N) (MjSpec.attach is linear in the size of
the spec attached to, so one by one is quadratic: 13-15 s for 1000 unicycles, 1.5-1.7 s in groups).
The grouped scene is the one-by-one scene: every name and every number of the compiled model."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim import robots
from sim.scenes import MODELS_DIR, _attach_agents, _group_prefixes, prefix


@pytest.mark.parametrize("n", [1, 9, 10, 11, 99, 100, 101, 999, 1000, 1001, 12345])
def test_group_prefixes_name_every_agent_once(n):
    groups = _group_prefixes(n)
    seen = [i for _, members in groups for i, _ in members]
    assert seen == list(range(n))
    assert all(outer + inner == prefix(i) for outer, members in groups for i, inner in members)
    assert len({outer for outer, _ in groups}) == len(groups)  # one prefix per group (its defaults' names)
    assert max(len(m) for _, m in groups) <= 10 * max(1.0, np.sqrt(n))


def _one_by_one(parent, template, anchors):
    for i in range(anchors.shape[0]):
        frame = parent.worldbody.add_frame(name=f"{prefix(i)}mount", pos=anchors[i])
        parent.attach(template.copy(), prefix=prefix(i), frame=frame)


def _scene(robot, n, attach):
    r = robots.get(robot)
    template = mujoco.MjSpec.from_file(str(MODELS_DIR / r.robot_file))
    for key in list(template.keys):
        template.delete(key)
    parent = mujoco.MjSpec.from_file(str(MODELS_DIR / r.env_file))
    parent.option.timestep, parent.option.integrator = template.option.timestep, template.option.integrator
    parent.option.gravity = template.option.gravity  # (as build_scene does)
    attach(parent, template, np.array(r.anchors(n), float).reshape(n, 3))
    return parent, parent.compile()


@pytest.mark.parametrize("robot, n", [("unicycle", 1), ("vtol", 4), ("unicycle", 23), ("diffdrive", 12), ("vtol", 31)])
def test_grouped_scene_is_the_one_by_one_scene(robot, n):
    spec, grouped = _scene(robot, n, _attach_agents)
    _, single = _scene(robot, n, _one_by_one)
    for field in dir(single):
        value = getattr(single, field)
        if field.startswith("_") or field.startswith("name_") or field == "names" or not isinstance(value, np.ndarray):
            continue  # (the names' buffer holds the same names in another order: compared by id below)
        np.testing.assert_array_equal(getattr(grouped, field), value, err_msg=field)
    for kind, count in (("BODY", "nbody"), ("JOINT", "njnt"), ("ACTUATOR", "nu"), ("SITE", "nsite"),
                        ("GEOM", "ngeom"), ("SENSOR", "nsensor"), ("CAMERA", "ncam"), ("LIGHT", "nlight")):
        obj = getattr(mujoco.mjtObj, f"mjOBJ_{kind}")
        names = lambda m: [mujoco.mj_id2name(m, obj, i) for i in range(getattr(m, count))]  # noqa: E731
        assert names(grouped) == names(single), kind
    last = single.joint(single.njnt - 1).name
    assert last.startswith(prefix(n - 1)) and grouped.joint(last).id == single.njnt - 1
    # the spec saves and loads again (Scene.physics reads the scene through its MJCF)
    again = mujoco.MjModel.from_xml_string(spec.to_xml())
    assert again.nbody == grouped.nbody and again.nu == grouped.nu


def _files(tmp_path, robot_option: str, env_option: str = ""):
    from types import SimpleNamespace

    (tmp_path / "r.xml").write_text(f'<mujoco model="r">{robot_option}<worldbody><body name="b">'
                                    '<freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
    (tmp_path / "e.xml").write_text(f'<mujoco model="e">{env_option}<worldbody/></mujoco>')
    return SimpleNamespace(name="r", robot_file="r.xml", env_file="e.xml")


def test_the_robot_files_options_are_carried_or_refused(tmp_path, monkeypatch):
    """Every <option> attribute a robot file sets reaches the scene (before, all but timestep,
    integrator and gravity were dropped without a word); one the environment sets otherwise, one
    MjSpec has no field for, and a <flag> are refused, each named."""
    import sim.scenes as scenes

    monkeypatch.setattr(scenes, "MODELS_DIR", tmp_path)
    r = _files(tmp_path, '<option timestep="0.001" impratio="10" cone="elliptic"/>', '<option cone="elliptic"/>')
    assert scenes._carried_options(r) == ("timestep", "integrator", "gravity", "impratio", "cone")
    r = _files(tmp_path, '<option impratio="10"/>', '<option impratio="5"/>')
    with pytest.raises(ValueError, match=r"<option impratio>: the robot file r\.xml says '10', the environment file e\.xml '5'"):
        scenes._carried_options(r)
    r = _files(tmp_path, '<option><flag contact="disable"/></option>')
    with pytest.raises(ValueError, match=r"r\.xml sets <option><flag>.*set it in the environment file e\.xml"):
        scenes._carried_options(r)
    r = _files(tmp_path, '<option apirate="10"/>')
    with pytest.raises(ValueError, match=r"sets <option apirate=\.\.\.>, which the scene cannot carry"):
        scenes._carried_options(r)


def test_the_diffdrive_scene_keeps_its_elliptic_cone():
    from sim.scenes import build_scene

    m = build_scene(robots.get("diffdrive"), 12).model
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.opt.timestep == 0.002
