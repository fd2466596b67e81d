"""The benchmark scripts' measuring code runs on tiny cases, so that a change of the library
under them shows here and not at the next benchmark run (bench_render stopped at its first case
for a whole round: build_scene had come to take a Robot, not a name). Their figures are not
checked here (they time a shared machine); the rows' shape and their sense are."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import load_file_module

ROOT = Path(__file__).resolve().parents[1]


def _bench(name: str):
    return load_file_module(ROOT / "bench" / f"bench_{name}.py", f"bench_{name}_under_test")


@pytest.mark.gl
def test_bench_render_measures_a_tiny_case():
    row = _bench("render").bench("unicycle", 2, 0.1, (96, 160), repeat=1)  # the panel's smallest height
    assert row["frames"] == 4 and row["size"] == "96x160"
    for key in ("no_panel", "panel"):
        assert row[key]["fps"] > 0 and row[key]["wall_s"] > 0
    assert 0 < row["panel_share_of_frame_time"] < 1


def test_bench_physics_measures_a_tiny_case():
    row = _bench("physics").physics_rtf("unicycle", 2, 0.1, "published", repeat=1)
    assert row["agents"] == 2 and row["sim_seconds"] == 0.1
    assert row["realtime_factor"] > 0 and row["scene_build_s"] > 0 and row["physics_steps_per_s"] > 0
    assert row["envelope_inside"] in (True, False)
