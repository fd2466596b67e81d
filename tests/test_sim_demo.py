"""The main job: synthesis cache logic and a quick smoke run of the other stages."""

from __future__ import annotations

import sim  # noqa: F401  (first: selects MUJOCO_GL=egl before MuJoCo loads its GL module)

import json
import subprocess

import lpvctrl
from sim import demo


def _fake_cli(calls):
    def run(args):
        calls.append(args)
        plant, out = args[1], args[args.index("--out") + 1]
        lpvctrl.published_controller(plant).save(out)
        return subprocess.CompletedProcess(args, 0, "", "")
    return run


def test_cache_key_depends_on_options():
    assert demo.cache_key("vtol", ["--mode", "vertex"]) != demo.cache_key("vtol", ["--mode", "grid"])
    assert demo.cache_key("vtol", ["--mode", "vertex"]) == demo.cache_key("vtol", ["--mode", "vertex"])
    assert demo.cache_key("vtol", []) != demo.cache_key("unicycle", [])


def test_synthesis_cache_hit_stale_and_corrupt(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(demo, "_lpvctrl_cli", _fake_cli(calls))
    path, hit = demo.cached_controller("vtol", tmp_path, log=lambda m: None)
    assert not hit and path.is_file() and len(calls) == 1
    path2, hit = demo.cached_controller("vtol", tmp_path, log=lambda m: None)
    assert hit and path2 == path and len(calls) == 1          # taken from the cache
    path.write_text("{ corrupt")
    _, hit = demo.cached_controller("vtol", tmp_path, log=lambda m: None)
    assert not hit and len(calls) == 2                          # corrupt: re-done
    lpvctrl.published_controller("unicycle").save(path)
    _, hit = demo.cached_controller("vtol", tmp_path, log=lambda m: None)
    assert not hit and len(calls) == 3                          # other plant: re-done
    assert lpvctrl.load_controller(path).plant_name == "vtol"


def test_demo_quick_smoke(tmp_path, capsys):
    assert demo.main(["--quick", "--no-synthesis", "--no-videos", "--no-figures", "--out", str(tmp_path)]) == 0
    times = json.loads((tmp_path / "demo_times.json").read_text())
    assert set(times["stages_s"]) == {"fidelity", "physics"}
    for name in ("fidelity_unicycle.json", "fidelity_vtol.png", "closedloop_unicycle_30.json",
                 "compare_vtol.png"):
        assert (tmp_path / name).is_file(), name
    assert "stage times" in capsys.readouterr().out
