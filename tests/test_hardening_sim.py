"""Issue 8: every ``python -m sim.*`` entry point refuses bad input like ``lpvctrl`` does (exit 2,
one line, no traceback), and an unavailable MUJOCO_GL backend gets the project's own error."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODULES = ["closedloop", "compare", "demo", "fidelity", "render"]


def _run(args, gl="egl", timeout=240):
    env = dict(os.environ, MUJOCO_GL=gl, PYTHONPATH=str(ROOT))
    env.pop("PYOPENGL_PLATFORM", None)  # MuJoCo sets it in this process once a test has rendered
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.integration
@pytest.mark.parametrize("module", MODULES)
@pytest.mark.parametrize("gl", ["nonsense", "osmesa"])
def test_unavailable_gl_backend_is_one_line(module, gl):
    if gl == "osmesa":
        import ctypes.util

        if ctypes.util.find_library("OSMesa"):
            pytest.skip("OSMesa is installed here")
    r = _run([f"sim.{module}", "--help"], gl=gl)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"MUJOCO_GL={gl}: MuJoCo's OpenGL backend is not available" in lines[0]
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("args", [
    ["sim.closedloop", "unicycle", "--controller", "{bad}"],
    ["sim.compare", "unicycle", "--controller", "{bad}"],
    ["sim.render", "unicycle", "--controller", "{bad}", "--out", "{d}/v.mp4"],
    ["sim.closedloop", "unicycle", "--out", "/proc/x.json"],
    ["sim.compare", "unicycle", "--plot", "{d}/file/x.png"],
    ["sim.fidelity", "unicycle", "--out", "{d}/f.txt"],
    ["sim.demo", "--out", "{d}/file"],
])
def test_bad_input_is_one_line_before_work(tmp_path, args):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "lpvctrl-controller/1", "plant": "unicycle", "params": "rho1"}')
    (tmp_path / "file").write_text("keep")
    before = sorted(os.listdir(tmp_path))
    r = _run([a.format(bad=bad, d=tmp_path) for a in args])
    assert r.returncode == 2, r.stderr
    err = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith(("usage:", " "))]
    assert len(err) == 1 and "error:" in err[0] and "Traceback" not in r.stderr, r.stderr
    assert sorted(os.listdir(tmp_path)) == before and (tmp_path / "file").read_text() == "keep"
