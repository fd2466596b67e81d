"""The main job: a quick smoke run of its stages (the synthesis cache is tested in test_cache.py)."""

from __future__ import annotations

import json

from sim import demo


def test_demo_quick_smoke(tmp_path, capsys):
    assert demo.main(["--quick", "--no-synthesis", "--no-videos", "--no-figures", "--out", str(tmp_path)]) == 0
    times = json.loads((tmp_path / "demo_times.json").read_text())
    assert set(times["stages_s"]) == {"ahead", "fidelity", "physics"}  # the fidelity reports run ahead, in parallel
    for name in ("fidelity_unicycle.json", "fidelity_vtol.png", "closedloop_unicycle_30.json",
                 "compare_vtol.png"):
        assert (tmp_path / name).is_file(), name
    assert "stage times" in capsys.readouterr().out
