"""Every model and scene compiles, is fully named, and steps without a MuJoCo warning."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim.robots import get
from sim.scenes import MODELS_DIR, build_scene

SCENE_FILES = sorted(MODELS_DIR.glob("*/scene.xml"))
ROBOT_FILES = sorted(MODELS_DIR.glob("*/robot.xml"))
N_STEPS = 500


def _assert_no_warnings(data: mujoco.MjData, what: str) -> None:
    counts = {mujoco.mjtWarning(i).name: int(data.warning[i].number) for i in range(len(data.warning))}
    bad = {k: v for k, v in counts.items() if v}
    assert not bad, f"{what}: MuJoCo warnings {bad}"


def _step_random(model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
    """Step under bounded random control: actuators within ctrlrange, and for unactuated
    models bounded random generalized forces around gravity compensation."""
    lo, hi = model.actuator_ctrlrange.T if model.nu else (None, None)
    mass = np.array([model.body_subtreemass[model.jnt_bodyid[j]] for j in range(model.njnt)])
    for _ in range(N_STEPS):
        if model.nu:
            data.ctrl[:] = rng.uniform(lo, hi)
        else:
            data.qfrc_applied[:] = 0.0
            for j in range(model.njnt):
                dof = model.jnt_dofadr[j]
                axis = model.jnt_axis[j]
                if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE and axis[2] > 0.5:
                    data.qfrc_applied[dof] = mass[j] * -model.opt.gravity[2]
                data.qfrc_applied[dof] += 0.2 * mass[j] * rng.uniform(-1, 1)
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))


@pytest.mark.parametrize("path", SCENE_FILES + ROBOT_FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_file_compiles_and_steps(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    if model.nkey:
        mujoco.mj_resetDataKeyframe(model, data, 0)
    _step_random(model, data, np.random.default_rng(0))
    _assert_no_warnings(data, str(path))


def test_scene_files_exist():
    assert {p.parent.name for p in SCENE_FILES} >= {"unicycle", "vtol", "arena"}
    from sim.robots import ROBOTS

    # one robot.xml per registered robot, and no unregistered one
    assert {p.parent.name for p in ROBOT_FILES} == {r.robot_file.split("/")[0] for r in ROBOTS.values()}
    for folder in ("unicycle", "vtol", "arena"):
        assert (MODELS_DIR / folder / "README.md").is_file(), folder


@pytest.mark.parametrize("path", ROBOT_FILES, ids=lambda p: p.parent.name)
def test_robot_has_operating_point_key(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nkey >= 1


@pytest.mark.parametrize("path", SCENE_FILES + ROBOT_FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_element_named(path):
    spec = mujoco.MjSpec.from_file(str(path))
    groups = {
        "body": spec.bodies[1:], "geom": spec.geoms, "joint": spec.joints, "site": spec.sites,
        "actuator": spec.actuators, "sensor": spec.sensors, "camera": spec.cameras,
        "light": spec.lights, "key": spec.keys, "material": spec.materials,
        "texture": spec.textures,
    }
    unnamed = [kind for kind, elems in groups.items() for e in elems if not e.name]
    assert not unnamed, f"{path}: unnamed elements of kind {unnamed}"


@pytest.mark.parametrize("robot,n", [("unicycle", 2), ("unicycle", 7), ("vtol", 2), ("vtol", 4)])
def test_assembled_scene_steps(robot, n):
    scene = build_scene(get(robot), n)
    model = scene.model
    data = mujoco.MjData(model)
    assert model.njnt == 3 * n
    joint = "yaw" if robot == "unicycle" else "pitch"
    for i in range(n):
        assert model.joint(scene.name(i, joint)).id >= 0
    if robot == "unicycle":
        assert model.nu == 3 * n
        assert model.site(scene.name(n - 1, "hand")).id >= 0
    # the robot file's physics options are carried into the assembled scene
    single = mujoco.MjModel.from_xml_path(str(MODELS_DIR / robot / "robot.xml"))
    assert model.opt.timestep == single.opt.timestep
    assert model.opt.integrator == single.opt.integrator
    np.testing.assert_array_equal(model.opt.gravity, single.opt.gravity)
    _step_random(model, data, np.random.default_rng(1))
    _assert_no_warnings(data, f"{robot} x{n}")


def test_bad_scene_arguments():
    with pytest.raises(ValueError, match="robot"):
        get("quadrotor")
    with pytest.raises(TypeError, match="expected a sim.robots.Robot"):  # the floor resolves no name
        build_scene("unicycle", 3)
    with pytest.raises(ValueError, match="n_agents"):
        build_scene(get("unicycle"), 0)


def test_vtol_mass_matrix_is_diagonal():
    """MATH §7.2 step 1: CoM at the joint anchor makes M = diag(m, m, Iyy)."""
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "vtol" / "robot.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    data.qpos[model.joint("pitch").qposadr[0]] = 0.3
    mujoco.mj_forward(model, data)
    full = np.zeros((3, 3))
    mujoco.mj_fullM(model, data, full)
    m = model.body("airframe").mass[0]
    iyy = model.body("airframe").inertia[1]
    np.testing.assert_allclose(full, np.diag([m, m, iyy]), atol=1e-9)


def test_unicycle_servo_time_constant():
    """MATH §7.1 (a): servo time constant <= 0.02 s on all three joints."""
    model = mujoco.MjModel.from_xml_path(str(MODELS_DIR / "unicycle" / "robot.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    full = np.zeros((3, 3))
    mujoco.mj_fullM(model, data, full)
    for a, j in (("servo_x", "slide_x"), ("servo_y", "slide_y"), ("servo_yaw", "yaw")):
        kv = -model.actuator(a).biasprm[2]
        dof = model.joint(j).dofadr[0]
        assert full[dof, dof] / kv <= 0.02


@pytest.mark.parametrize("robot", ["unicycle", "vtol"])
def test_dm_control_named_views_match_the_assembled_model(robot):
    """dm_control's named views of the same scene agree with MuJoCo's own named accessors:
    the agent prefixes survive the MjSpec attach and the MJCF round trip."""
    sc = build_scene(get(robot), 4)
    physics = sc.named_physics()
    data = mujoco.MjData(sc.model)
    rng = np.random.default_rng(3)
    data.qpos[:] = rng.uniform(-0.5, 0.5, sc.model.nq)
    physics.data.qpos[:] = data.qpos
    mujoco.mj_forward(sc.model, data)
    physics.forward()
    for i in range(4):
        for j in range(sc.model.njnt):
            name = sc.model.joint(j).name
            if name.startswith(f"agent{i}/"):
                assert physics.named.data.qpos[name] == pytest.approx(data.joint(name).qpos)
        for k in range(sc.model.nsite):
            name = sc.model.site(k).name
            if name.startswith(f"agent{i}/"):
                np.testing.assert_allclose(physics.named.data.site_xpos[name], data.site(name).xpos, atol=1e-9)


def test_far_view_scene_keeps_the_physics_and_drops_the_small_geoms():
    """Beyond FAR_VIEW_AGENTS agents a unicycle keeps its chassis and hand marker only: the same
    masses, inertias and trajectory, bit for bit, as with all seven geoms, and 5 geoms fewer an
    agent (what MuJoCo poses at every force evaluation)."""
    from sim.scenes import FAR_VIEW_AGENTS

    r = get("unicycle")
    n = 8
    thin, full = build_scene(r, n, far_view=True).model, build_scene(r, n, far_view=False).model
    assert full.ngeom - thin.ngeom == 5 * n
    assert build_scene(r, FAR_VIEW_AGENTS).model.ngeom == FAR_VIEW_AGENTS * 7 + 2  # the default: all up to 64
    for f in ("body_mass", "body_inertia", "dof_M0", "site_pos", "actuator_gainprm", "actuator_biasprm"):
        np.testing.assert_array_equal(getattr(thin, f), getattr(full, f), err_msg=f)
    rng = np.random.default_rng(4)
    q0, v0, c = rng.uniform(-2, 2, full.nq), rng.uniform(-3, 3, full.nv), rng.uniform(-5, 5, full.nu)
    out = []
    for m in (thin, full):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:], d.ctrl[:] = q0, v0, c
        mujoco.mj_step(m, d, nstep=25)
        out.append((d.qpos.copy(), d.qvel.copy(), d.site_xpos.copy()))
    assert np.max(np.abs(out[0][0] - q0)) > 0.01
    for a, b in zip(*out):
        assert np.array_equal(a, b)


def test_far_view_geoms_are_checked():
    """A far view that names a geom the robot lacks, or one asked of a robot that names none, is a
    one-line error naming the robot; a robot without far_view_geoms keeps all its geoms at any N."""
    import copy

    r = copy.copy(get("unicycle"))
    r.far_view_geoms = ("chassis", "antenna")
    with pytest.raises(ValueError, match=r"robot 'unicycle': far_view_geoms names geoms \['antenna'\]"):
        build_scene(r, 3, far_view=True)
    v = copy.copy(get("vtol"))  # no far view of its own
    with pytest.raises(ValueError, match="far_view: robot 'vtol' names no far_view_geoms"):
        build_scene(v, 3, far_view=True)
    assert build_scene(v, 70).model.ngeom == build_scene(v, 70, far_view=False).model.ngeom
