"""sim/ as dm_control shapes it (issue 18): a robot's name is resolved once at the entry point, and
what a run needs travels with it: one render resolves the name once, reads each plant file once
and compiles the scene once; the trajectory carries the Robot and its compiled scene; the floor
refuses a name; the physical controller's certificate lives in the one synthesis cache."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import mujoco
import pytest


class _Walk:
    """Counters of one walk from a robot name to its outputs: ``names`` (registry look-ups by
    name), ``plant_files`` (plant files read, by file name), ``scenes`` (scenes compiled, by robot
    file). Installed with monkeypatch: the registry's dict, the plant reader and the MuJoCo spec
    loader of sim.scenes are wrapped; the robots' remembered plants are forgotten first."""

    def __init__(self, monkeypatch):
        import lpvctrl.model.plantfile as pf
        import sim.robots.base as base
        import sim.scenes as scenes

        self.names, self.plant_files, self.scenes = Counter(), Counter(), Counter()
        walk = self

        class CountingRegistry(dict):
            def __getitem__(self, key):
                walk.names[key] += 1
                return super().__getitem__(key)

        monkeypatch.setattr(base, "ROBOTS", CountingRegistry(base.ROBOTS))
        for r in base.ROBOTS.values():
            monkeypatch.setattr(r, "_plants", {}, raising=False)
        real_read = pf.read_capped

        def read_capped(path, what, limit):
            if what == "plant file":
                walk.plant_files[Path(path).name] += 1
            return real_read(path, what, limit)

        monkeypatch.setattr(pf, "read_capped", read_capped)
        robot_files = {str(scenes.MODELS_DIR / r.robot_file) for r in base.ROBOTS.values()}

        class Spec:  # build_scene reads the robot file once per scene it compiles
            def __new__(cls):  # (an empty spec, as the scene's groups of robots are assembled in)
                return mujoco.MjSpec()

            @staticmethod
            def from_file(path):
                if path in robot_files:
                    walk.scenes[Path(path).parent.name] += 1
                return mujoco.MjSpec.from_file(path)

        monkeypatch.setattr(scenes, "mujoco", SimpleNamespace(MjSpec=Spec))
        # the library's published-gains lookup compares a plant with the two shipped examples, whose
        # files it reads once per process (memoised, lpvctrl.paper): read here, before the counting
        import lpvctrl

        lpvctrl.published_for(lpvctrl.load_plant("vtol"))  # (compares with both examples)
        self.plant_files.clear()


@pytest.mark.parametrize("robot", ["unicycle", "vtol"])
def test_a_recording_resolves_the_name_once_and_builds_once(robot, monkeypatch, tmp_path):
    from sim.render import render

    walk = _Walk(monkeypatch)
    render(robot, None, None, seconds=0.2, n_agents=2, progress=False, rerun=tmp_path / "run.rrd")
    assert (tmp_path / "run.rrd").stat().st_size > 0
    assert walk.names == {robot: 1}
    # the paper plant (the published gains') and the physical plant (to tell which one the run is):
    # each read once
    assert walk.plant_files == {f"{robot}.toml": 1, f"{robot}_physical.toml": 1}
    assert walk.scenes == {robot: 1}


@pytest.mark.gl
def test_a_video_and_a_sheet_resolve_the_name_once_and_compile_once(monkeypatch, tmp_path):
    # the VTOL's view reads its plant (the trim derivatives) and hides the model's rotor discs:
    # from the robot's remembered plant, on the run's own scene
    from sim.render import render

    walk = _Walk(monkeypatch)
    render("vtol", None, tmp_path / "v.mp4", seconds=0.2, n_agents=2, size=(96, 64), fps=10, progress=False,
           panel=False, sheet=tmp_path / "s.png", rerun=tmp_path / "r.rrd")
    assert all((tmp_path / f).stat().st_size > 0 for f in ("v.mp4", "s.png", "r.rrd"))
    assert walk.names == {"vtol": 1}
    assert walk.plant_files == {"vtol.toml": 1, "vtol_physical.toml": 1}
    assert walk.scenes == {"vtol": 1}


def test_the_trajectory_carries_the_robot_and_its_scene():
    import lpvctrl
    from sim.closedloop import consensus_summary, run_scenario
    from sim.robots import get

    r = get("unicycle")
    traj = run_scenario(r, lpvctrl.published_controller("unicycle"), 2, 0.1)
    assert traj.robot is r and traj.scene.robot is r and traj.scene.n_agents == 2
    assert traj.qpos.shape[1] == traj.scene.model.nq
    assert consensus_summary(traj, 0.0)["robot"] == "unicycle"  # JSON carries the name


def test_the_floor_refuses_a_name():
    from sim.robots import get
    from sim.scenes import build_scene, scene_path

    with pytest.raises(TypeError, match=r"expected a sim.robots.Robot \(resolve a name with sim.robots.get\)"):
        build_scene("unicycle", 2)
    assert scene_path(get("vtol")).name == "scene.xml"


def test_a_robot_reads_a_plant_file_again_when_it_changes(tmp_path, monkeypatch):
    from lpvctrl.model.plantfile import example_path
    from sim.robots.base import Robot

    src = example_path("unicycle").read_text()
    f = tmp_path / "p.toml"
    f.write_text(src)
    r = Robot()
    a = r.load_plant(str(f))
    assert r.load_plant(str(f)) is a  # remembered
    f.write_text(src.replace('name = "unicycle"', 'name = "unicycle_edited"', 1) + "\n")
    b = r.load_plant(str(f))
    assert b is not a and b.name == "unicycle_edited"  # the file changed (its size): read again


def test_every_robot_attribute_is_declared():
    # the engine and the entry points read these without probing (no getattr(r, ..., default))
    from sim.robots import Robot, names

    declared = {"name", "plant", "physical_plant", "robot_file", "env_file", "model_dir", "defaults",
                "actuators_modelled", "render_lift", "render_edge_width", "scenario_axes", "stress",
                "compare_physical"}
    assert declared <= set(vars(Robot))
    import sim.robots as robots

    for n in names():
        extra = set(vars(type(robots.get(n)))) - set(vars(Robot))
        undeclared = {a for a in extra if not a.startswith("_") and not callable(getattr(type(robots.get(n)), a))}
        assert not undeclared, f"robot {n!r} sets attributes the Robot base does not declare: {undeclared}"


def test_the_physical_certificate_lives_in_the_one_cache():
    # no second cache in sim/: the certificate under options the synthesis does not take is kept by
    # lpvctrl.synth.cache (its key, file name and content hash), and sim/ builds no LMI
    import inspect

    import sim.closedloop as cl
    from lpvctrl.synth import cache

    src = inspect.getsource(cl.physical_controller)
    assert "cached_certificate" in src and "hashlib" not in src and "write_json_atomic" not in src
    assert "cached_certificate" in cache.__all__
    sim_root = Path(cl.__file__).parent
    lmi_words = ("cvxpy", "lpvctrl.lmi.affine", "lpvctrl.lmi.analysis", "lpvctrl.lmi.hold", "lpvctrl.lmi.lifted",
                 "lpvctrl.lmi.synthesis", "hold_certificate(", "certify(")
    hits = [f"{p.relative_to(sim_root)}: {w}" for p in sim_root.rglob("*.py") for w in lmi_words if w in p.read_text()]
    assert not hits, hits
