"""Rendering: a few frames at a small size decode with the expected count and size; bad input."""

from __future__ import annotations

import numpy as np
import pytest

import lpvctrl
from sim import render as R


def test_parse_size():
    assert R.parse_size("640x480") == (640, 480)
    with pytest.raises(ValueError, match="--size"):
        R.parse_size("640")
    with pytest.raises(ValueError, match="--size"):
        R.parse_size("8x8")


def test_bad_inputs_give_clear_errors_and_no_video(tmp_path, capsys):
    out = tmp_path / "v.mp4"
    ctrl = tmp_path / "c.json"
    assert R.main(["boat", "--controller", "published", "--out", str(out)]) == 2
    assert "unknown robot" in capsys.readouterr().err
    assert R.main(["unicycle", "--controller", str(tmp_path / "none.json"), "--out", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    ctrl.write_text("{ not json")
    assert R.main(["unicycle", "--controller", str(ctrl), "--out", str(out)]) == 2
    assert "not valid JSON" in capsys.readouterr().err
    lpvctrl.published_controller("vtol").save(ctrl)
    assert R.main(["unicycle", "--controller", str(ctrl), "--out", str(out)]) == 2
    assert "vtol" in capsys.readouterr().err
    assert R.main(["unicycle", "--controller", "published", "--out", str(out), "--agents", "1"]) == 2
    assert "at least 2" in capsys.readouterr().err
    assert R.main(["unicycle", "--controller", "published", "--out", str(tmp_path / "v.avi")]) == 2
    assert ".mp4" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.mp4")) and not list(tmp_path.glob(".*mp4"))


def test_no_ffmpeg_is_a_clear_error(monkeypatch):
    import imageio_ffmpeg

    def missing():
        raise RuntimeError("no binary")

    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", missing)
    monkeypatch.setattr(R.shutil, "which", lambda name: None)
    with pytest.raises(R.RenderError, match="ffmpeg"):
        R.ensure_ffmpeg()


def test_no_opengl_is_a_clear_error(monkeypatch):
    class Broken:
        def __init__(self, *a, **k):
            raise RuntimeError("gladLoadGL error")

    monkeypatch.setattr(R.mujoco, "Renderer", Broken)
    from sim.scenes import build_scene

    with pytest.raises(R.RenderError, match="MUJOCO_GL=egl"):
        R._make_renderer(build_scene("unicycle", 2).model, 64, 48, 100)


def test_text_overlay_draws():
    frame = np.zeros((40, 200, 3), np.uint8)
    R.TextOverlay(14).draw(frame, ["t = 1.00 s"])
    assert frame.max() > 200


@pytest.mark.gl
@pytest.mark.parametrize("robot", ["unicycle", "vtol"])
def test_small_render_decodes(tmp_path, robot):
    import mediapy

    from sim.closedloop import run_scenario
    from sim.scenes import build_scene

    ctrl = lpvctrl.published_controller(robot)
    traj = run_scenario(robot, ctrl, 3 if robot == "unicycle" else 2, 0.3)
    out = tmp_path / f"{robot}.mp4"
    R.render_trajectory(traj, build_scene(robot, traj.n_agents).model, out, size=(96, 64),
                        fps=20, progress=False)
    R.ensure_ffmpeg()
    video = mediapy.read_video(out)
    assert video.shape == (7, 64, 96, 3)       # floor(0.3 s * 20 fps) + 1 frames
    assert video.std() > 1.0                     # not a blank picture
    assert not list(tmp_path.glob(".*mp4"))     # temp file moved away
