"""Issue 22 items 1-2: SIGTERM (what timeout, a CI cancel, docker stop and batch schedulers send)
is the same clean stop as Ctrl-C: solver child processes ended, temp files removed, exit 143."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _env(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1", MUJOCO_GL="egl",
               LPVCTRL_CACHE_DIR=str(tmp_path / "cache"))
    return env


def test_stop_exit_codes_and_words():
    from lpvctrl.atomic import Terminated, stop_exit_code, stop_words

    assert stop_exit_code(Terminated()) == 143 == 128 + signal.SIGTERM
    assert stop_exit_code(Terminated(signal.SIGHUP)) == 129 and "SIGHUP" in stop_words(Terminated(signal.SIGHUP))
    assert stop_exit_code(KeyboardInterrupt()) == 130
    assert "SIGTERM" in stop_words(Terminated()) and "Ctrl-C" in stop_words(KeyboardInterrupt())
    assert isinstance(Terminated(), KeyboardInterrupt)  # every Ctrl-C cleanup path runs for it


def test_sigterm_handler_only_inside_the_block():
    from lpvctrl.atomic import sigterm_as_interrupt, sigterm_handled

    assert not sigterm_handled()
    before = signal.signal(signal.SIGHUP, signal.SIG_DFL)  # (the suite may run under nohup)
    try:
        with sigterm_as_interrupt():
            assert sigterm_handled() and sigterm_handled(signal.SIGHUP)
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
        signal.signal(signal.SIGHUP, signal.SIG_IGN)  # nohup: left ignored
        with sigterm_as_interrupt():
            assert sigterm_handled() and not sigterm_handled(signal.SIGHUP)
    finally:
        signal.signal(signal.SIGHUP, before)


@pytest.mark.integration
def test_sigterm_during_sdpa_solve_ends_the_child(tmp_path):
    """lpvctrl synth (SDPA in a forked child) killed with SIGTERM mid-solve: exit 143, the child
    gone, no controller file and no temp file."""
    psutil = pytest.importorskip("psutil")
    out = tmp_path / "v.json"
    proc = subprocess.Popen([sys.executable, "-m", "lpvctrl", "synth", "vtol", "--out", str(out), "--quiet"],
                            cwd=tmp_path, env=_env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    me = psutil.Process(proc.pid)
    children = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and proc.poll() is None:
        children = me.children(recursive=True)
        if children:
            break
        time.sleep(0.05)
    assert children, "no SDPA child process appeared (the solve did not start in 120 s)"
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err.decode()
    assert b"SIGTERM" in err and b"Traceback" not in err, err.decode()
    _, alive = psutil.wait_procs(children, timeout=10)
    assert not alive, f"solver children still alive after SIGTERM: {alive}"
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".json") or ".tmp" in p.name]


@pytest.mark.integration
@pytest.mark.parametrize("entry", ["lpvctrl", "sim"])
def test_sigterm_while_writing_removes_the_temp_file(tmp_path, entry):
    """SIGTERM while an output is being written (sim.render encoding its video): exit 143 and
    nothing beside the target, neither the target nor its hidden .tmp file."""
    out = tmp_path / "v.mp4"
    code = textwrap.dedent(f"""
        import os, signal, sys, time
        from lpvctrl.atomic import atomic_output

        def work(argv=None):
            with atomic_output({str(out)!r}) as tmp:
                tmp.write_bytes(b"half a video")
                print("writing", flush=True)
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(30)
            return 0

        if {entry!r} == "sim":
            from sim import render
            render._main = lambda args: work()
            sys.exit(render.main(["unicycle", "--controller", "published", "--out", {str(out)!r}]))
        else:
            from lpvctrl.app import cli
            cli._run = work
            sys.exit(cli.main([]))
    """)
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(tmp_path), capture_output=True,
                          timeout=60)
    assert proc.returncode == 143, proc.stderr.decode()
    assert b"writing" in proc.stdout
    assert b"SIGTERM" in proc.stderr and b"Traceback" not in proc.stderr, proc.stderr.decode()
    assert sorted(p.name for p in tmp_path.iterdir()) == [], list(tmp_path.iterdir())


@pytest.mark.integration
@pytest.mark.parametrize("sig,code,words", [("SIGTERM", 143, "terminated (SIGTERM)"), ("SIGHUP", 129, "hung up (SIGHUP)")])
def test_stop_signal_in_sim_entry_point(tmp_path, sig, code, words):
    """python -m sim.* entry points (sim._cli.entry_point): SIGTERM exits 143, SIGHUP 129, one line."""
    src = textwrap.dedent(f"""
        import os, signal, sys, time
        from sim._cli import entry_point

        signal.signal(signal.SIGHUP, signal.SIG_DFL)  # as in a terminal (the suite may run under nohup)

        @entry_point("sim.test")
        def main(argv=None):
            os.kill(os.getpid(), signal.{sig})
            time.sleep(30)
            return 0

        sys.exit(main())
    """)
    proc = subprocess.run([sys.executable, "-c", src], cwd=tmp_path, env=_env(tmp_path), capture_output=True,
                          timeout=60, start_new_session=True)
    assert proc.returncode == code, proc.stderr.decode()
    assert proc.stderr.decode().strip() == f"sim.test: {words}; stopped, no output written"
