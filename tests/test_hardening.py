"""Issue 8, the three promise-breakers: a controller file carries its plant (certify checks that
plant, never a path the file names), a tampered cache entry is never served, and Ctrl-C during a
native solve stops the command (status 130, one line, outputs untouched)."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lpvctrl.app.cli import main
from lpvctrl.model.controller import content_sha256
from lpvctrl.model.plantfile import example_path, load_plant, plant_from_dict, plant_sha256, plant_to_dict
from lpvctrl.synth.cache import cached_synthesis

ROOT = Path(__file__).resolve().parents[1]


# -- (a) the controller carries its plant ---------------------------------------------------------

def test_plant_data_round_trips_and_hash_ignores_spelling(tmp_path, unicycle):
    p2 = plant_from_dict(plant_to_dict(unicycle))
    assert plant_sha256(p2) == plant_sha256(unicycle)
    for k in unicycle.parts:
        np.testing.assert_array_equal(p2.parts[k], unicycle.parts[k])
    # comments and spacing do not change the hash; a number does
    f = tmp_path / "u.toml"
    f.write_text("# another comment\n" + example_path("unicycle").read_text().replace("tau_bar = 0.09", "tau_bar =  0.09"))
    assert plant_sha256(load_plant(f)) == plant_sha256(unicycle)
    f.write_text(example_path("unicycle").read_text().replace("tau_bar = 0.09", "tau_bar = 0.1"))
    assert plant_sha256(load_plant(f)) != plant_sha256(unicycle)


@pytest.fixture
def vtol_file(tmp_path, synth_vtol, vtol):
    """The session's VTOL controller written as `lpvctrl synth` writes it."""
    path = tmp_path / "v.json"
    synth_vtol.controller.with_plant(vtol).save(path)
    return path


def test_certify_uses_the_embedded_plant_not_plant_source(tmp_path, capsys, vtol_file, vtol):
    """Issue 8 case 1: a gain +1000 fails against its own plant; pointing plant_source at another
    plant (today's attack) changes nothing, and the output names the plant checked and its hash."""
    d = json.loads(vtol_file.read_text())
    assert d["plant_sha256"] == plant_sha256(vtol)
    d["gains"]["Da"][0][0][0] += 1000.0
    easy = tmp_path / "easy.toml"  # a plant on which the tampered controller would not even fit
    easy.write_text(example_path("unicycle").read_text())
    d["info"]["plant_source"] = str(easy)
    d["content_sha256"] = content_sha256(d)  # whoever edits a gain can rehash the file (issue 22 item 3)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    rc = main(["certify", str(bad)])
    out = capsys.readouterr().out
    assert rc == 1 and "certificate: FAILED" in out
    assert f"plant 'vtol' sha256 {plant_sha256(vtol)} (embedded in the controller file)" in out


def test_certify_with_a_named_plant_compares_the_hash(tmp_path, capsys, vtol_file):
    other = tmp_path / "vtol2.toml"
    other.write_text(example_path("vtol").read_text().replace("tau_bar = 0.45", "tau_bar = 0.5"))
    assert main(["certify", str(vtol_file), "--plant", str(other)]) == 2
    err = capsys.readouterr().err
    assert "--plant" in err and "is not the plant this controller was designed for" in err
    assert err.count("\n") == 1


def test_embedded_plant_data_and_hash_must_agree(tmp_path, capsys, vtol_file):
    d = json.loads(vtol_file.read_text())
    d["plant_data"]["delay"]["tau_bar"] = 0.3  # an easier plant, hash left alone
    f = tmp_path / "edited.json"
    f.write_text(json.dumps(d))
    assert main(["certify", str(f)]) == 2
    assert "plant_sha256: expected the sha256 of plant_data" in capsys.readouterr().err


def test_old_controller_without_plant_data(tmp_path, capsys, vtol_file, vtol):
    d = json.loads(vtol_file.read_text())
    del d["plant_data"], d["plant_sha256"], d["content_sha256"]  # as an older version wrote it
    d["info"]["plant_source"] = "vtol"
    old = tmp_path / "old.json"
    old.write_text(json.dumps(d))
    assert main(["certify", str(old)]) == 2
    err = capsys.readouterr().err
    assert "carries no plant data" in err and "lpvctrl synth" in err and "--plant" in err


# -- (b) the cache serves only what the synthesis wrote --------------------------------------------

@pytest.fixture
def counted_synthesis(monkeypatch, synth_unicycle):
    import lpvctrl.synth.pipeline as pipeline

    import functools

    calls = []

    @functools.wraps(pipeline.synthesize)  # the cache key reads synthesize's signature for its defaults
    def fake(plant, **options):
        calls.append(options)
        return dataclasses.replace(synth_unicycle)

    monkeypatch.setattr(pipeline, "synthesize", fake)
    return calls


def test_a_tampered_cache_entry_is_not_served(tmp_path, capsys, counted_synthesis, synth_unicycle):
    """Issue 8 case 2: a gain edited inside an entry (valid JSON, key and certificate untouched)."""
    c1, _, hit = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert not hit
    (path,) = tmp_path.glob("unicycle-*.json")
    d = json.loads(path.read_text())
    d["gains"]["Ma"][0][0][0] += 1000.0
    path.write_text(json.dumps(d, indent=1))
    c2, _, hit2 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    err = capsys.readouterr().err
    assert not hit2 and len(counted_synthesis) == 2
    assert "content hash does not match" in err and err.count("\n") == 1
    np.testing.assert_array_equal(c2.gains["Ma"], synth_unicycle.controller.gains["Ma"])
    # the redone entry is served again
    _, _, hit3 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert hit3 and len(counted_synthesis) == 2


def test_a_rehashed_tampered_entry_fails_the_solver_free_checks(tmp_path, capsys, counted_synthesis):
    """The content hash is not a signature: whoever edits a gain can recompute it. The re-checks
    catch a gain that changes the frozen loops at the vertices."""
    from lpvctrl.synth.cache import entry_sha256

    cached_synthesis("unicycle", tmp_path, mode="vertex")
    (path,) = tmp_path.glob("unicycle-*.json")
    d = json.loads(path.read_text())
    d["gains"]["Ma"][0][0][0] += 1000.0
    d["content_sha256"] = content_sha256(d)
    d["info"]["entry_sha256"] = entry_sha256(d)
    path.write_text(json.dumps(d))
    _, _, hit = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert not hit and "gains do not match its certificate" in capsys.readouterr().err
    d = json.loads(path.read_text())
    d["info"]["certificate"]["gamma_certified"] = d["info"]["certificate"]["gamma_claimed"] * 2  # contradictory
    d["content_sha256"] = content_sha256(d)
    d["info"]["entry_sha256"] = entry_sha256(d)
    path.write_text(json.dumps(d))
    _, _, hit = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert not hit and "inconsistent" in capsys.readouterr().err and len(counted_synthesis) == 3


# -- (c) Ctrl-C during a native solve ---------------------------------------------------------------

def _interrupt(args, trigger: str, delay: float, cwd: Path) -> tuple[int, str, str, float]:
    """Run `python -m lpvctrl ARGS`, send SIGINT ``delay`` s after ``trigger`` appears on its
    stdout or stderr; (returncode, stdout, stderr, seconds from SIGINT to exit)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "lpvctrl", *args], cwd=cwd, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    seen = {"out": b"", "err": b""}
    fds = {"out": p.stdout.fileno(), "err": p.stderr.fileno()}
    for fd in fds.values():
        os.set_blocking(fd, False)
    t_end = time.time() + 120
    try:
        while trigger.encode() not in seen["out"] + seen["err"]:
            assert p.poll() is None, f"ended before {trigger!r}: {seen}"
            assert time.time() < t_end
            for k, fd in fds.items():
                try:
                    seen[k] += os.read(fd, 65536)
                except BlockingIOError:
                    pass
            time.sleep(0.02)
        time.sleep(delay)
        t0 = time.time()
        p.send_signal(signal.SIGINT)
        for fd in fds.values():
            os.set_blocking(fd, True)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    out, err = (seen["out"] + out).decode(), (seen["err"] + err).decode()
    return p.returncode, out, err, time.time() - t0


@pytest.mark.slow
@pytest.mark.parametrize("solver", ["CLARABEL", "SDPA", "SCS"])
def test_ctrl_c_during_synth_solve(tmp_path, solver):
    out = tmp_path / "x.json"
    out.write_text('{"before": true}')
    rc, _, err, dt = _interrupt(["synth", "vtol", "--out", str(out), "--solver", solver],
                                "synthesis:", 0.8, tmp_path)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 130, err
    # Clarabel calls back into Python, SCS returns "interrupted" at once, and SDPA (whose native
    # loop holds the GIL) runs in a forked child that the parent kills
    assert dt < 3.0
    assert len(lines) == 2 and lines[0].startswith("synthesis:") and "interrupted (Ctrl-C)" in lines[1]
    assert "Traceback" not in err
    assert out.read_text() == '{"before": true}' and sorted(os.listdir(tmp_path)) == ["x.json"]


@pytest.mark.slow
def test_ctrl_c_during_certify_solve(tmp_path, vtol_file):
    rc, out, err, dt = _interrupt(["certify", str(vtol_file)], "sha256", 0.5, tmp_path)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 130 and dt < 3.0 and len(lines) == 1 and "interrupted (Ctrl-C)" in lines[0], err
    assert "PASSED" not in out and "Traceback" not in err
