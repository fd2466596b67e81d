"""The main job: a quick smoke run of its stages (the synthesis cache is tested in test_cache.py).

In the default suite on one robot (the unicycle: its fidelity report, its 5- and 30-agent physics
runs and its network twin); every registered robot's run is under ``integration`` (.ci/run's second
command; 25 s of CPU). Each robot's fidelity report and physics-vs-network comparison is also tested
on its own (test_sim_fidelity.py, test_sim_diffdrive.py, test_vtol_rotor.py, test_sim_closedloop.py).
"""

from __future__ import annotations

import json

import pytest

from sim import demo


def _smoke(out, capsys, robots: list[str] | None, files: tuple[str, ...]):
    argv = ["--quick", "--no-synthesis", "--no-videos", "--no-figures", "--out", str(out)]
    if robots is not None:
        argv += ["--robots", ",".join(robots)]
    assert demo.main(argv) == 0
    times = json.loads((out / "demo_times.json").read_text())
    # several robots' fidelity reports run ahead on the worker pool, one runs in its stage
    ahead = {"ahead"} if robots is None or len(robots) > 1 else set()
    assert set(times["stages_s"]) == {"fidelity", "physics"} | ahead
    assert times["quick"] is True
    for name in files:
        assert (out / name).is_file(), name
    assert "stage times" in capsys.readouterr().out
    return times


def test_demo_quick_smoke_one_robot(tmp_path, capsys):
    times = _smoke(tmp_path, capsys, ["unicycle"],
                   ("fidelity_unicycle.json", "fidelity_unicycle.png", "closedloop_unicycle_5.json",
                    "closedloop_unicycle_30.json", "compare_unicycle.png"))
    assert times["robots"] == ["unicycle"]
    # only the chosen robot's outputs
    assert not list(tmp_path.glob("*vtol*")) and not list(tmp_path.glob("*diffdrive*"))


@pytest.mark.integration
def test_demo_quick_smoke(tmp_path, capsys):
    _smoke(tmp_path, capsys, None,
           ("fidelity_unicycle.json", "fidelity_vtol.png", "fidelity_diffdrive.json", "closedloop_unicycle_30.json",
            "closedloop_vtol_4.json", "compare_vtol.png", "compare_diffdrive.png"))


def test_jobs_ahead_start_only_after_what_they_need(tmp_path, capsys):
    """The first stage's scheduler: a job runs once every job it needs has succeeded; one whose
    prerequisite failed is left to its stage (not in the results); the others all run."""
    import helpers

    log = tmp_path / "log.txt"
    jobs = [("ok", "a"), ("ok", "b"), ("fail", "c"), ("ok", "after_a_b"), ("ok", "after_c")]
    needs = {("ok", "after_a_b"): [("ok", "a"), ("ok", "b")], ("ok", "after_c"): [("fail", "c")]}
    res = demo._solve_ahead(jobs, tmp_path, 2, log, needs=needs, run=helpers.logged_job)
    assert set(res) == {("ok", "a"), ("ok", "b"), ("ok", "after_a_b")} and res[("ok", "a")] == "result a"
    lines = log.read_text().split("\n")
    assert lines.index("start after_a_b") > max(lines.index("end a"), lines.index("end b"))
    assert "start after_c" not in lines
    assert "left to its stage (RuntimeError: job c fails)" in capsys.readouterr().out
