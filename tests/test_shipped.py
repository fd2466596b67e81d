"""The certified controllers shipped with the project (lpvctrl/synth/shipped.py, issue 17): used in
place of a synthesis only after a check by content and a re-check of their held-loop certificates
from the stored multipliers (numpy, no solver); anything edited, stale or failing is refused."""

import json
import shutil

import numpy as np
import pytest

import lpvctrl
from lpvctrl.synth import shipped
from lpvctrl.synth.cache import full_options

def _with_physical_plant():
    from sim.robots import ROBOTS, get

    return tuple(r for r in ROBOTS if get(r).physical_plant)


#: every robot with a physical plant ships its certified controller (all of them certify a hold)
ROBOTS_SHIPPED = _with_physical_plant()


def _options(robot):
    from sim.closedloop import physical_options

    return physical_options(robot)


@pytest.fixture(scope="module")
def unicycle():
    name, plant, opts, cert_opts = _options("unicycle")
    sc = shipped.find(name, plant, full_options(opts))
    assert sc is not None, f"no usable shipped controller for {name}"
    ctrl, cert = sc.controller(plant, full_options(opts))
    return name, plant, opts, cert_opts, sc, ctrl, cert


@pytest.mark.parametrize("robot", ROBOTS_SHIPPED)
def test_every_shipped_controller_matches_its_plant_file_and_design(robot):
    # a plant file or [design] edited without `python -m sim.certified write ROBOT` leaves a stale file: refused
    name, plant, opts, _ = _options(robot)
    path = shipped.shipped_path(name)
    data = json.loads(path.read_text())
    assert data["plant_sha256"] == lpvctrl.model.plantfile.plant_sha256(plant), f"{path.name} is stale: its plant changed"
    assert data["options"] == json.loads(json.dumps(full_options(opts), sort_keys=True, default=str)), \
        f"{path.name} is stale: its synthesis options changed"
    assert shipped.find(name, plant, full_options(opts), quiet=True) is not None


def test_the_shipped_unicycle_certificates_hold_when_re_checked(unicycle):
    name, plant, opts, cert_opts, sc, ctrl, cert = unicycle
    assert cert.passed and cert.gamma_certified == pytest.approx(ctrl.gamma, rel=1e-9)
    box = next(c for c in cert.checks if c.name == "hold_box")
    assert box.data["max_eig"] < 0 and box.data["fine_max_eig"] < 0 and box.data["n_lmis"] > 0
    c2 = sc.certificate(plant, ctrl, cert_opts)
    assert c2 is not None and c2.passed
    assert c2.coverage.model_error is not None and c2.coverage.hold == pytest.approx(0.01)


def test_a_multiplier_edited_and_rehashed_fails_its_re_check(unicycle, tmp_path):
    name, plant, opts, _, sc, _, _ = unicycle
    data = json.loads(shipped.shipped_path(name).read_text())
    entry = next(e for e in data["certificates"] if e["role"] == "synthesis")
    entry["values"]["gamma"] *= 0.5  # claims half the gamma its multipliers prove
    data["sha256"] = shipped._sha(data)
    bad = tmp_path / "edited.json"
    bad.write_text(json.dumps(data))
    sc2 = shipped.find(name, plant, full_options(opts), path=bad)
    assert sc2 is not None  # hash and content checks pass: only the certificate can tell
    with pytest.raises(ValueError, match="does not hold"):
        sc2.controller(plant, full_options(opts))


def test_an_edited_file_and_another_plant_are_refused(unicycle, tmp_path, capsys):
    name, plant, opts, _, _, _, _ = unicycle
    src = shipped.shipped_path(name)
    edited = tmp_path / "edited.json"
    edited.write_text(src.read_text().replace('"hold": 0.01', '"hold": 0.02', 1))
    assert shipped.find(name, plant, full_options(opts), path=edited) is None
    assert "content hash" in capsys.readouterr().err
    other = lpvctrl.load_plant("unicycle")  # the paper's plant, not the physical one
    assert shipped.find(name, other, full_options(opts), path=src) is None
    assert "other plant data" in capsys.readouterr().err
    assert shipped.find(name, plant, dict(full_options(opts), hold_iter=3), path=src) is None
    assert "other synthesis options" in capsys.readouterr().err


def test_an_empty_cache_takes_the_shipped_controller_without_a_solver(unicycle, tmp_path, monkeypatch):
    import lpvctrl.synth.pipeline as pipeline
    from lpvctrl.lmi import lmisolve

    name, plant, opts, cert_opts, _, ctrl, _ = unicycle

    import functools

    def no_solver(*a, **k):
        raise AssertionError("a solver was called")

    monkeypatch.setattr(pipeline, "synthesize", functools.wraps(pipeline.synthesize)(no_solver))
    monkeypatch.setattr(lmisolve.LMIProblem, "_solve", no_solver)
    got, _, hit = lpvctrl.cached_synthesis(name, tmp_path, **opts)
    assert hit and got.info["shipped"] == f"{name}.json"
    assert all(np.array_equal(a, b) for k in got.gains for a, b in zip(got.gains[k], ctrl.gains[k]))
    again, _, hit2 = lpvctrl.cached_synthesis(name, tmp_path, **opts)  # now an ordinary cache entry
    assert hit2 and again.gamma == got.gamma
    from lpvctrl.synth.cache import cached_certificate

    cert, note = cached_certificate(name, plant, got, cert_opts, tmp_path)
    assert cert["passed"] and "shipped multipliers" in note


def test_python_m_sim_certified_check_passes(capsys):
    from sim.certified import main

    assert main(["check", "unicycle"]) == 0
    assert "holds" in capsys.readouterr().out


def test_a_shipped_record_given_as_a_controller_file_is_refused_with_a_hint(tmp_path, capsys):
    from lpvctrl.app.cli import main
    from lpvctrl.model.controller import SHIPPED_FORMAT
    from lpvctrl.synth.shipped import FORMAT, shipped_path

    assert SHIPPED_FORMAT == FORMAT  # the hint names the shipped records' format
    out = tmp_path / "r.npz"
    from lpvctrl.model.plantfile import example_path

    assert main(["simulate", str(example_path("unicycle_physical")),
                 "--controller", str(shipped_path("unicycle_physical")), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "'lpvctrl-certified/1'" in err and "shipped certified record" in err and not out.exists()
