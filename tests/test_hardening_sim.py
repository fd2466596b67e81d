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


BAD_INPUT = [
    ["sim.closedloop", "unicycle", "--controller", "{bad}"],
    ["sim.compare", "unicycle", "--controller", "{bad}"],
    ["sim.render", "unicycle", "--controller", "{bad}", "--out", "{d}/v.mp4"],
    ["sim.closedloop", "unicycle", "--out", "/proc/x.json"],
    ["sim.compare", "unicycle", "--plot", "{d}/file/x.png"],
    ["sim.fidelity", "unicycle", "--out", "{d}/f.txt"],
    ["sim.demo", "--out", "{d}/file"],
]


def _bad_input_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "lpvctrl-controller/1", "plant": "unicycle", "params": "rho1"}')
    (tmp_path / "file").write_text("keep")
    return bad, sorted(os.listdir(tmp_path))


def _one_line_and_nothing_written(tmp_path, before, code, stderr):
    assert code == 2, stderr
    err = [ln for ln in stderr.splitlines() if ln.strip() and not ln.startswith(("usage:", " "))]
    assert len(err) == 1 and "error:" in err[0] and "Traceback" not in stderr, stderr
    assert sorted(os.listdir(tmp_path)) == before and (tmp_path / "file").read_text() == "keep"


@pytest.mark.parametrize("args", BAD_INPUT, ids=lambda a: " ".join(a[:1] + a[2:3]))
def test_bad_input_is_one_line_before_work(tmp_path, capsys, args):
    """Each command's main() in process, as its ``python -m`` entry runs it (the wrapper of
    sim/_cli.py; an argparse error is its SystemExit 2); one of them as a process below."""
    import importlib

    bad, before = _bad_input_files(tmp_path)
    argv = [a.format(bad=bad, d=tmp_path) for a in args]
    main = importlib.import_module(argv[0]).main
    try:
        code = main(argv[1:])
    except SystemExit as exc:
        code = exc.code
    _one_line_and_nothing_written(tmp_path, before, code, capsys.readouterr().err)


def test_bad_input_is_one_line_before_work_as_a_process(tmp_path):
    """The same through ``python -m sim.closedloop``: what a person sees, from a fresh interpreter."""
    bad, before = _bad_input_files(tmp_path)
    r = _run([a.format(bad=bad, d=tmp_path) for a in BAD_INPUT[0]])
    _one_line_and_nothing_written(tmp_path, before, r.returncode, r.stderr)
