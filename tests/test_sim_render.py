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
    from sim.robots import get
    from sim.scenes import build_scene

    with pytest.raises(R.RenderError, match="MUJOCO_GL=egl"):
        R._make_renderer(build_scene(get("unicycle"), 2).model, 64, 48, 100)


def test_text_overlay_draws():
    frame = np.zeros((40, 200, 3), np.uint8)
    R.TextOverlay(14).draw(frame, ["t = 1.00 s"])
    assert frame.max() > 200


@pytest.mark.gl
@pytest.mark.parametrize("robot", ["unicycle", "vtol"])
def test_small_render_decodes(tmp_path, robot):
    import mediapy

    from sim.closedloop import run_scenario

    ctrl = lpvctrl.published_controller(robot)
    traj = run_scenario(robot, ctrl, 3 if robot == "unicycle" else 2, 0.3)
    out = tmp_path / f"{robot}.mp4"
    R.render_trajectory(traj, traj.scene.model, out, size=(96, 64),
                        fps=20, progress=False, panel=False)
    R.ensure_ffmpeg()
    video = mediapy.read_video(out)
    assert video.shape == (7, 64, 96, 3)       # floor(0.3 s * 20 fps) + 1 frames
    assert video.std() > 1.0                     # not a blank picture
    assert not list(tmp_path.glob(".*mp4"))     # temp file moved away
    # with the panel: the frame is the 3D view plus a panel max(240, W/2) wide
    out2 = tmp_path / f"{robot}_panel.mp4"
    R.render_trajectory(traj, traj.scene.model, out2, size=(320, 240),
                        fps=20, progress=False)
    video = mediapy.read_video(out2)
    assert video.shape == (7, 240, 320 + 240, 3)
    assert video[:, :, 320:].mean() > 200       # the panel: mostly white plot background


@pytest.mark.gl
def test_sheet_is_a_2x3_grid_and_shows_the_gust(tmp_path):
    from PIL import Image

    from sim.closedloop import run_scenario

    traj = run_scenario("vtol", lpvctrl.published_controller("vtol"), 2, 1.6)
    model = traj.scene.model
    out = tmp_path / "sheet.png"
    R.render_sheet(traj, model, out, times=[0, 0.3, 0.6, 1.2, 1.4, 1.6], size=(320, 240), tile_width=280)
    with Image.open(out) as img:
        size = img.size
    th = round(240 * 280 / (320 + 240))
    assert size == (3 * 280 + 2 * 4, 2 * th + 4)
    # the gust (from t = 1 s) adds the cyan arrow geometry and an overlay line: only in frames after 1 s
    with R.FrameMaker(traj, model, size=(160, 120), panel=False) as fm:
        from sim.robots.vtol import GUST_RGBA

        def gust_arrows():
            sc = fm._renderer.scene
            return sum(1 for g in sc.geoms[:sc.ngeom] if np.allclose(g.rgba, GUST_RGBA)
                       and g.type == R.mujoco.mjtGeom.mjGEOM_ARROW)

        fm.view3d(fm.sample(0.5))
        assert gust_arrows() == 0
        assert not fm.view.decorate(fm._renderer.scene, fm.data, fm.sample(0.5))
        fm.view3d(fm.sample(1.2))
        assert gust_arrows() == 2   # one gust arrow per gusted agent
        assert fm.view.decorate(fm._renderer.scene, fm.data, fm.sample(1.2))[0].startswith("GUST on agent 0, 1")


def test_sheet_times_and_outputs_are_checked(tmp_path, capsys):
    assert R.parse_times(None, 10.0) == [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]
    assert R.parse_times("0,1,2,3,4,5", 5.0) == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    with pytest.raises(ValueError, match="--sheet-times: expected 6 times"):
        R.parse_times("1,2", 5.0)
    with pytest.raises(ValueError, match=r"--sheet-times: expected times in \[0, 5\]"):
        R.parse_times("0,1,2,3,4,9", 5.0)
    assert R.main(["unicycle", "--controller", "published"]) == 2
    assert "expected an output" in capsys.readouterr().err
    assert R.main(["unicycle", "--controller", "published", "--sheet", str(tmp_path / "s.jpg")]) == 2
    assert ".png" in capsys.readouterr().err
    assert R.main(["unicycle", "--controller", "published", "--rerun", str(tmp_path / "r.txt")]) == 2
    assert ".rrd" in capsys.readouterr().err
    assert R.main(["unicycle", "--controller", "published", "--sheet", str(tmp_path / "s.png"),
                   "--seconds", "2", "--sheet-times", "0,1,2,3,4,5"]) == 2
    assert "--sheet-times" in capsys.readouterr().err
    assert R.main(["unicycle", "--controller", "published", "--out", str(tmp_path / "v.mp4"),
                   "--visual-gain", "5"]) == 2
    assert "--visual-gain" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


@pytest.mark.gl
def test_envelope_is_shown_live_and_in_the_certificate_line():
    from sim.closedloop import run_scenario

    traj = run_scenario("unicycle", lpvctrl.published_controller("unicycle"), 3, 1.0)
    inside = traj.t < 0.5
    traj.envelope_series = {"inside": inside, "violations": {"rate rho1": ~inside}}
    traj.envelope = {"inside": False, "certificate": {"gamma": 0.5, "coverage": "box and rate only"}}
    model = traj.scene.model
    with R.FrameMaker(traj, model, size=(320, 240), panel=True) as fm:
        assert fm.cert_lines[0] == "certified gamma = 0.5, covers: box and rate only"
        assert fm.cert_lines[1].startswith("run LEFT the envelope at t = 0.50 s (rate rho1)")
        a, b = fm.frame(0.2), fm.frame(0.8)
        assert a.shape == b.shape == (240, 320 + 240, 3)
        pa, pb = a[4:10, 326:360].reshape(-1, 3).mean(0), b[4:10, 326:360].reshape(-1, 3).mean(0)
        assert pa[1] > pa[0] and pb[0] > pb[1]    # panel status: green inside, red outside


def _draw_glyph_by_glyph(ov, frame, lines, xy=(8, 8), box_rgb=None):
    """The overlay's first implementation, one glyph at a time: the reference for the line-at-a-time one."""
    x0, y0 = xy
    H, W = frame.shape[:2]
    width = max(len(s) for s in lines) * ov.w + 8
    height = len(lines) * (ov.h + 2) + 6
    if y0 < 0:
        y0 = max(0, H + y0 - height)
    x1, y1 = min(W, x0 + width), min(H, y0 + height)
    box = frame[y0:y1, x0:x1].astype(np.float32)
    if box_rgb is None:
        frame[y0:y1, x0:x1] = (0.45 * box).astype(np.uint8)
    else:
        frame[y0:y1, x0:x1] = (0.25 * box + 0.75 * np.asarray(box_rgb, np.float32)).astype(np.uint8)
    for li, line in enumerate(lines):
        y = y0 + 3 + li * (ov.h + 2)
        for ci, ch in enumerate(line):
            x = x0 + 4 + ci * ov.w
            if x + ov.w > W or y + ov.h > H:
                break
            a = ov.glyph(ch)[..., None]
            region = frame[y:y + ov.h, x:x + ov.w].astype(np.float32)
            frame[y:y + ov.h, x:x + ov.w] = (region * (1 - a) + 255.0 * a).astype(np.uint8)
    return frame


@pytest.mark.parametrize("size, xy, box", [(14, (8, 8), None), (10, (8, -8), (20, 110, 45)), (16, (150, 5), None),
                                           (12, (3, 30), (150, 30, 25)), (14, (197, 8), None)])
def test_text_overlay_equals_the_glyph_by_glyph_drawing(size, xy, box):
    """Line at a time = glyph at a time, pixel for pixel, on a noisy frame: lines cut at the right
    edge, lines below the bottom edge, an empty line, a bottom-anchored box, a repeated line (the
    line cache)."""
    rng = np.random.default_rng(size)
    lines = ["t =   1.25 s   sigma = 2   N = 5", "", "tau = 0.090 s  |x| rms = 0.0123",
             "certificate: gamma 0.3746 over the box [0.1, 0.5]; tau <= 0.09 s", "t =   1.25 s   sigma = 2   N = 5"]
    ov = R.TextOverlay(size)
    for trial in range(2):  # the second pass draws from the cached line masks
        base = rng.integers(0, 256, (48, 200, 3), dtype=np.uint8)
        got = ov.draw(base.copy(), lines, xy=xy, box_rgb=box)
        ref = _draw_glyph_by_glyph(ov, base.copy(), lines, xy=xy, box_rgb=box)
        assert not np.array_equal(ref, base)  # something was drawn
        assert np.array_equal(got, ref)


def test_a_large_formation_draws_each_robot_as_a_disc_coloured_by_its_error():
    from sim.closedloop import run_scenario
    from sim.view import error_rgba

    np.testing.assert_allclose(error_rgba([0.0, 1.0, 2.0, -1.0])[:, :3],
                               [[0.15, 0.8, 0.2], [0.95, 0.15, 0.2], [0.95, 0.15, 0.2], [0.15, 0.8, 0.2]], atol=1e-7)
    N = R.TRAIL_MAX_AGENTS + 6
    traj = run_scenario("unicycle", lpvctrl.published_controller("unicycle"), N, 1.0)
    with R.FrameMaker(traj, traj.scene.model, size=(320, 240), panel=False) as fm:
        assert not fm.trails
        norms = np.linalg.norm(traj.x, axis=2)
        assert fm.err_ref == pytest.approx(norms[0].max())
        colours = []
        for t in (0.0, traj.t[-1]):
            fm.frame(t)
            sc = fm._renderer.scene
            discs = [sc.geoms[k] for k in range(sc.ngeom) if sc.geoms[k].type == int(R.mujoco.mjtGeom.mjGEOM_CYLINDER)
                     and abs(sc.geoms[k].size[0] - fm.disc_r) < 1e-9]
            assert len(discs) == N
            colours.append(np.array([g.rgba[:3] for g in discs]))
        worst = int(np.argmax(norms[0]))
        assert colours[0][worst, 0] > 0.9 and colours[0][worst, 1] < 0.2  # the worst at t = 0: red
        # one decade below the start is a third of the way to green: the end is greener than the start
        k = traj.t.size - 1
        assert norms[k].max() < norms[0].max() / 10
        assert colours[1][:, 1].mean() > colours[0][:, 1].mean() + 0.2


def test_render_defaults_to_the_robots_physical_controller(tmp_path, monkeypatch, capsys):
    """python -m sim.render ROBOT without --controller renders the robot's physical, certified
    controller, as python -m sim.closedloop runs it ('published' still picks the paper's gains)."""
    from sim import closedloop
    from sim.closedloop import load_controller_for

    asked = []

    def physical(robot, cache_dir=None, progress=False):  # the published pair stands in (no certificate work here)
        asked.append(robot)
        return load_controller_for(robot, None)

    monkeypatch.setattr(closedloop, "physical_controller", physical)
    sheet = tmp_path / "s.png"
    assert R.main(["unicycle", "--seconds", "0.2", "--agents", "3", "--sheet", str(sheet), "--no-progress",
                   "--size", "320x240"]) == 0
    assert asked == ["unicycle"] and sheet.is_file()
    assert R.main(["unicycle", "--controller", "published", "--seconds", "0.2", "--agents", "3", "--sheet",
                   str(tmp_path / "p.png"), "--no-progress", "--size", "320x240"]) == 0
    assert asked == ["unicycle"]  # not asked again
