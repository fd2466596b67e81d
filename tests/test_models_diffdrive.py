"""The differential-drive robot (models/diffdrive/): it compiles, is fully named, assembles into
N-agent scenes, steps under bounded random control without a MuJoCo warning, and its wheels obey
the rolling kinematics of a differential drive (known answers from statics and kinematics)."""

from __future__ import annotations

import sim  # noqa: F401  (first: selects MUJOCO_GL=egl before MuJoCo loads its GL module)

import mujoco
import numpy as np
import pytest

import lpvctrl
from sim.robots import get
from sim.scenes import MODELS_DIR, build_scene

FOLDER = MODELS_DIR / "diffdrive"
FILES = [FOLDER / name for name in ("robot.xml", "scene.xml", "floor.xml")]
G = 9.81


def _warnings(data: mujoco.MjData) -> dict:
    counts = {mujoco.mjtWarning(i).name: int(data.warning[i].number) for i in range(len(data.warning))}
    return {k: v for k, v in counts.items() if v}


def _scene() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(FOLDER / "scene.xml"))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("orbit").id)
    return model, data


def _geometry(model: mujoco.MjModel) -> dict:
    """Wheel radius r, track b, collision tyre half-width hw, motor kv, read from the model."""
    tyre_l, tyre_r = model.geom("tyre_left"), model.geom("tyre_right")
    b = float(model.body("wheel_left").pos[1] - model.body("wheel_right").pos[1])
    return {"r": float(tyre_l.size[0]), "b": b, "hw": float(tyre_l.size[1]),
            "kv": float(model.actuator("motor_left").gainprm[0]),
            "mu": float(tyre_l.friction[0])}


def _caster_share(model, data) -> float:
    """Lever rule: the caster's share of the weight, (x_axle - x_com) / (x_axle - x_caster),
    from the subtree centre of mass along the body's x axis (needs mj_forward)."""
    base = model.body("base").id
    R = data.xmat[base].reshape(3, 3)
    x_com = float((data.subtree_com[base] - data.xpos[base]) @ R[:, 0])
    x_caster = float(model.geom("caster").pos[0])
    return x_com / x_caster


def _body_velocity(model, data) -> tuple[float, float]:
    """(forward speed of the axle midpoint, world yaw rate) of the robot."""
    jnt = model.joint("root")
    R = data.xmat[model.body("base").id].reshape(3, 3)
    v = data.qvel[jnt.dofadr[0]:jnt.dofadr[0] + 3]
    w_local = data.qvel[jnt.dofadr[0] + 3:jnt.dofadr[0] + 6]
    return float(R[:, 0] @ v), float((R @ w_local)[2])


def _steady(model, data, w_left: float, w_right: float, settle: float = 1.5, average: float = 1.0):
    """Command constant wheel speeds from rest; mean (v, yaw rate, wheel speeds) after settling."""
    data.qvel[:] = 0.0
    data.ctrl[:] = [w_left, w_right]
    dof_l, dof_r = model.joint("wheel_left").dofadr[0], model.joint("wheel_right").dofadr[0]
    for _ in range(int(round(settle / model.opt.timestep))):
        mujoco.mj_step(model, data)
    acc = []
    for _ in range(int(round(average / model.opt.timestep))):
        mujoco.mj_step(model, data)
        acc.append((*_body_velocity(model, data), data.qvel[dof_l], data.qvel[dof_r]))
    assert not _warnings(data), _warnings(data)
    return np.mean(acc, axis=0)


# ----------------------------------------------------------------------------- files
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_file_compiles_and_every_element_is_named(path):
    spec = mujoco.MjSpec.from_file(str(path))
    groups = {
        "body": spec.bodies[1:], "geom": spec.geoms, "joint": spec.joints, "site": spec.sites,
        "actuator": spec.actuators, "sensor": spec.sensors, "camera": spec.cameras,
        "light": spec.lights, "key": spec.keys, "material": spec.materials,
        "texture": spec.textures,
    }
    unnamed = [kind for kind, elems in groups.items() for e in elems if not e.name]
    assert not unnamed, f"{path}: unnamed elements of kind {unnamed}"
    spec.compile()


def test_readme_and_key():
    assert (FOLDER / "README.md").is_file()
    model = mujoco.MjModel.from_xml_path(str(FOLDER / "robot.xml"))
    assert model.key("orbit").id >= 0


def test_structure_mass_and_hand_offset():
    """Two actuated hinge wheels, one free chassis, a few kg; the hand site sits d ahead of the
    axle with d = B_22 of the unicycle plant (MATH §6.2: B = diag(1, d))."""
    model = mujoco.MjModel.from_xml_path(str(FOLDER / "robot.xml"))
    types = sorted(int(t) for t in model.jnt_type)
    assert types == sorted(int(t) for t in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_HINGE,
                                            mujoco.mjtJoint.mjJNT_HINGE))
    assert model.nu == 2
    assert {model.actuator(i).trnid[0] for i in range(2)} == {
        model.joint("wheel_left").id, model.joint("wheel_right").id}
    total = float(model.body_subtreemass[model.body("base").id])
    assert 2.0 <= total <= 5.0
    d = lpvctrl.load_plant("unicycle").part("B_a2", [0.0, 0.5])[1, 1]
    np.testing.assert_allclose(model.site("hand").pos, [d, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(model.site("axle").pos, 0.0, atol=1e-12)
    # the wheel axle passes through the body origin (the axle midpoint)
    np.testing.assert_allclose(model.body("wheel_left").pos[[0, 2]], 0.0, atol=1e-12)
    np.testing.assert_allclose(model.body("wheel_left").pos, model.body("wheel_right").pos * [1, -1, 1])
    # the caster is frictionless (condim 1), the tyres have sliding friction (condim 3)
    assert model.geom("caster").condim == 1
    assert model.geom("tyre_left").condim == model.geom("tyre_right").condim == 3


def test_static_load_split_follows_the_lever_rule():
    """At rest the floor carries m g, split between the axle and the caster by the lever rule:
    caster share = (x_axle - x_com) / (x_axle - x_caster), with x measured along the body."""
    model, data = _scene()
    data.qvel[:] = 0.0
    data.ctrl[:] = 0.0
    for _ in range(1000):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    m = float(model.body_subtreemass[model.body("base").id])
    loads = {"caster": 0.0, "tyre": 0.0}
    f6 = np.zeros(6)
    for k in range(data.ncon):
        c = data.contact[k]
        names = {model.geom(c.geom1).name, model.geom(c.geom2).name}
        mujoco.mj_contactForce(model, data, k, f6)
        loads["caster" if "caster" in names else "tyre"] += f6[0]
    assert loads["caster"] + loads["tyre"] == pytest.approx(m * -model.opt.gravity[2], rel=1e-3)
    assert loads["caster"] / (loads["caster"] + loads["tyre"]) == pytest.approx(_caster_share(model, data), rel=1e-2)


# ----------------------------------------------------------------------------- stepping
def test_scene_steps_under_bounded_random_control():
    """2 s of random wheel setpoints over the whole ctrlrange (changed every 0.1 s): no warning,
    the chassis stays upright and on the floor."""
    model, data = _scene()
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for k in range(1000):
        if k % 50 == 0:
            data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert not _warnings(data), _warnings(data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    z_axis = data.xmat[model.body("base").id].reshape(3, 3)[:, 2]
    assert z_axis[2] > 0.95
    assert 0.04 < data.qpos[2] < 0.06


@pytest.mark.parametrize("n", [1, 2, 5])
def test_assembled_scene(n):
    """N agents attached under agent{i}/ to the arena with its collision floor: parked apart from
    each other, they step under random setpoints without warnings, and once stopped stand on the
    floor on both tyres and the caster."""
    scene = build_scene(get("diffdrive"), n)
    model = scene.model
    assert model.nu == 2 * n and model.njnt == 3 * n
    for i in range(n):
        for name in ("root", "wheel_left", "wheel_right"):
            assert model.joint(scene.name(i, name)).id >= 0
        assert model.site(scene.name(i, "hand")).id >= 0
        assert model.actuator(scene.name(i, "motor_left")).id >= 0
    single = mujoco.MjModel.from_xml_path(str(FOLDER / "robot.xml"))
    assert model.opt.timestep == single.opt.timestep
    assert model.opt.integrator == single.opt.integrator
    assert model.opt.cone == single.opt.cone
    if n > 1:
        gaps = np.linalg.norm(scene.anchors[:, None, :2] - scene.anchors[None, :, :2], axis=2)
        assert np.min(gaps[~np.eye(n, dtype=bool)]) > 0.5
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    lo, hi = model.actuator_ctrlrange.T
    for k in range(500):
        if k % 50 == 0:
            data.ctrl[:] = rng.uniform(lo, hi) * 0.5
        mujoco.mj_step(model, data)
    assert not _warnings(data), _warnings(data)
    # hard braking may lift a caster for a moment; stopped, every robot stands on all three
    data.ctrl[:] = 0.0
    for _ in range(500):
        mujoco.mj_step(model, data)
    touching = {model.geom(g).name for c in data.contact[:data.ncon] for g in (c.geom1, c.geom2)}
    for i in range(n):
        for g in ("tyre_left", "tyre_right", "caster"):
            assert scene.name(i, g) in touching


# ----------------------------------------------------------------------------- known answers
@pytest.mark.parametrize("omega", [4.0, 10.0, -20.0])
def test_equal_wheel_speeds_drive_straight_at_omega_r(omega):
    """Equal wheel speeds omega: forward speed omega r_eff and no yaw. The effective rolling radius
    of a soft contact lies between the loaded radius (the axle height z, r less the static
    penetration) and the free radius r: |v / (omega r) - 1| <= (r - z) / r, plus 0.1 % for the
    contact creep; nothing loads the wheel servo at constant speed (no rolling friction, no
    joint damping), so the wheels reach the setpoint."""
    model, data = _scene()
    geo = _geometry(model)
    v, yaw, wl, wr = _steady(model, data, omega, omega)
    z = float(data.qpos[2])
    assert wl == pytest.approx(omega, rel=1e-3) and wr == pytest.approx(omega, rel=1e-3)
    assert abs(v / (omega * geo["r"]) - 1) <= (geo["r"] - z) / geo["r"] + 1e-3
    assert abs(yaw) < 1e-6


@pytest.mark.parametrize("omega", [2.0, 4.0, -6.0])
def test_opposite_wheel_speeds_turn_at_2_omega_r_over_b(omega):
    """Wheel speeds (-omega, +omega): yaw rate 2 omega r / b. Two departures, both bounded in
    closed form. (1) Scrub (hw = 0 for the spherical collision tyres, which touch at one point;
    a cylinder's size[1] otherwise): a tyre touching at its two rim edges, b/2 -+ hw from the
    turning centre; when both slide the floor resists the turn with a moment mu N hw (N: the load
    on the two wheels), which the motors balance by torques mu N hw r / b each, i.e. a servo droop
    of at most dw = mu N hw r / (b kv): the yaw rate lies in [2 (omega - dw) r / b, 2 omega r / b].
    (2) Rolling: against the measured wheel speeds the yaw rate is 2 w_meas r / b within the
    effective-radius and creep allowance of the straight test (1 %), widened by the spread of the
    rim radii, hw / (b / 2)."""
    model, data = _scene()
    geo = _geometry(model)
    r, b, hw, kv, mu = geo["r"], geo["b"], geo["hw"], geo["kv"], geo["mu"]
    m = float(model.body_subtreemass[model.body("base").id])
    mujoco.mj_forward(model, data)
    n_wheels = m * G * (1.0 - _caster_share(model, data))
    droop = mu * n_wheels * hw * r / (b * kv)
    v, yaw, wl, wr = _steady(model, data, -omega, omega)
    hi = 2 * abs(omega) * r / b
    lo = 2 * (abs(omega) - droop) * r / b
    assert np.sign(yaw) == np.sign(omega)
    assert lo * (1 - 1e-2) <= abs(yaw) <= hi * (1 + 1e-2), (yaw, lo, hi)
    measured = (wr - wl) * r / b
    assert yaw == pytest.approx(measured, rel=1e-2 + hw / (b / 2))
    assert abs(v) < 0.05 * abs(omega) * r
