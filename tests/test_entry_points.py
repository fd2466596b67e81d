"""Every entry point starts: each bench script, each ``python -m sim.*`` command and each
``lpvctrl`` subcommand answers ``--help`` with exit 0, so a broken import cannot land again (the
subcommands in process, behind one start of ``python -m lpvctrl``)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = sorted(p.name for p in (ROOT / "bench").glob("*.py"))
SIM_MODULES = sorted(p.stem for p in (ROOT / "sim").glob("*.py")
                     if p.stem != "__init__" and "__main__" in p.read_text())


def _help(args):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    out = subprocess.run([sys.executable, *args, "--help"], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, f"{' '.join(args)} --help exited {out.returncode}:\n{out.stderr[-2000:]}"
    assert "usage:" in out.stdout
    return out.stdout


def test_the_lists_are_not_empty():
    assert BENCH and SIM_MODULES and "demo" in SIM_MODULES


@pytest.mark.parametrize("script", BENCH)
def test_bench_script_help(script):
    _help([f"bench/{script}"])


@pytest.mark.parametrize("module", SIM_MODULES)
def test_sim_module_help(module):
    _help(["-m", f"sim.{module}"])


def test_lpvctrl_help_starts():
    """`python -m lpvctrl --help` as a process: the package's entry module and its parser."""
    assert "synth" in _help(["-m", "lpvctrl"])


def test_lpvctrl_subcommand_help(capsys):
    """Each subcommand's --help through lpvctrl's main() in process (one interpreter start each
    was 0.4 s; the entry module itself is started above)."""
    from lpvctrl.app.cli import build_parser, main

    sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    assert {"synth", "certify", "simulate"} <= set(sub.choices)
    for name in sub.choices:
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0, name
        out = capsys.readouterr().out
        assert out.startswith("usage:") and f" {name}" in out.splitlines()[0], name
