"""Issue 22 item 3: a record printed as true is covered by a hash checked on load, and every print
of a certified gamma says whether it was re-checked ("recorded, not re-checked") or certified in
this run."""

import dataclasses
import functools
import json

import pytest

from lpvctrl.app.cli import main
from lpvctrl.model.controller import Controller, content_sha256, load_controller, record_note


@pytest.fixture
def ctrl_file(tmp_path, synth_unicycle, unicycle):
    path = tmp_path / "c.json"
    synth_unicycle.controller.with_plant(unicycle).save(path)
    return path


def _edit(path, fn, out):
    d = json.loads(path.read_text())
    fn(d)
    out.write_text(json.dumps(d))
    return out


def test_saved_file_carries_a_content_hash(ctrl_file):
    d = json.loads(ctrl_file.read_text())
    assert d["content_sha256"] == content_sha256(d)
    c = load_controller(ctrl_file)
    assert record_note(c) == "recorded, not re-checked (controller file; its content hash matches)"
    assert c.to_dict()["content_sha256"] == d["content_sha256"]  # a load-save round trip keeps it


@pytest.mark.parametrize("edit", [
    lambda d: d["info"]["certificate"]["coverage"].__setitem__("delay_rate", "any"),
    lambda d: d.__setitem__("gamma", d["gamma"] / 1000),
    lambda d: d["info"]["certificate"].__setitem__("gamma_certified", d["info"]["certificate"]["gamma_certified"] / 1000),
    lambda d: d["gains"]["Da"][0][0].__setitem__(0, d["gains"]["Da"][0][0][0] * 1.0001),
], ids=["coverage-delay-rate-any", "gamma-div-1000", "gamma-certified-div-1000", "gain"])
def test_edited_record_is_refused(tmp_path, capsys, ctrl_file, edit):
    bad = _edit(ctrl_file, edit, tmp_path / "bad.json")
    with pytest.raises(ValueError, match=r"controller file .*bad\.json: content_sha256: .*edited after it was written"):
        load_controller(bad)
    assert main(["certify", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "content_sha256" in err


def test_edited_record_is_refused_by_the_physics(tmp_path, capsys, ctrl_file):
    from sim import closedloop

    bad = _edit(ctrl_file, lambda d: d["info"]["certificate"]["coverage"].__setitem__("delay_rate", "any"),
                tmp_path / "bad.json")
    assert closedloop.main(["unicycle", "--controller", str(bad), "--agents", "3", "--seconds", "0.2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "content_sha256" in err[-1] and "Traceback" not in "\n".join(err)


def test_physics_says_recorded_not_rechecked(tmp_path, capsys, ctrl_file):
    from sim import closedloop

    assert closedloop.main(["unicycle", "--controller", str(ctrl_file), "--agents", "3", "--seconds", "0.2"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("envelope"))
    assert "recorded, not re-checked (controller file; its content hash matches)" in line
    # a file without a content hash (by hand, or an older version) loads, and says so
    old = _edit(ctrl_file, lambda d: d.pop("content_sha256"), tmp_path / "old.json")
    assert closedloop.main(["unicycle", "--controller", str(old), "--agents", "3", "--seconds", "0.2"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("envelope"))
    assert "recorded, not re-checked (controller file without a content hash" in line


def test_video_text_says_where_the_gamma_comes_from(ctrl_file, unicycle):
    from sim.envelope import coverage_of
    from sim.panel import CertificateView

    cov = coverage_of(load_controller(ctrl_file), unicycle)
    assert cov["checked"].startswith("recorded, not re-checked")
    view = CertificateView(gamma=cov["gamma"], certified=True, coverage="the box", delta=None, monitored=False,
                           inside=None, stayed_inside=None, first_exit=None, checked=cov["checked"])
    assert "(recorded, not re-checked (controller file" in view.lines()[0]


def test_notes_of_controllers_made_here(synth_unicycle):
    from lpvctrl.paper.published import published_controller

    assert record_note(synth_unicycle.controller) == "certified in this run"
    assert record_note(published_controller("unicycle")).startswith("not certified")
    c = Controller.from_dict(synth_unicycle.controller.to_dict())
    assert record_note(dataclasses.replace(c, gamma=c.gamma)) == "certified in this run"  # a copy is new work


def test_campaign_gamma_from_the_controller_is_labelled(ctrl_file, unicycle):
    from lpvctrl.campaign.runner import certified_gamma

    g, cover = certified_gamma("controller", unicycle, load_controller(ctrl_file))
    assert g > 0 and "recorded, not re-checked" in cover


def test_cache_hit_says_recorded(tmp_path, monkeypatch, synth_unicycle):
    import lpvctrl.synth.pipeline as pipeline
    from lpvctrl.synth.cache import cached_synthesis

    @functools.wraps(pipeline.synthesize)
    def fake(plant, **options):
        return dataclasses.replace(synth_unicycle)

    monkeypatch.setattr(pipeline, "synthesize", fake)
    c1, _, hit1 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    c2, _, hit2 = cached_synthesis("unicycle", tmp_path, mode="vertex")
    assert (hit1, hit2) == (False, True)
    assert record_note(c1) == "certified in this run"
    assert record_note(c2).startswith("recorded, not re-checked (synthesis cache entry unicycle-")


def test_physical_certificate_cache_is_hashed(tmp_path, monkeypatch):
    """sim.closedloop.physical_controller caches the certificate of design options the synthesis does
    not take (a mismatch without a hold: the VTOL's design with its hold taken out; with the hold the
    synthesis's own held-loop certificate covers the mismatch); an edited cache file is certified
    again, a kept one says 'recorded'."""
    import dataclasses
    import numpy as np

    import lpvctrl
    import lpvctrl.certify.certificate as C
    from sim.closedloop import physical_controller

    plant = lpvctrl.load_plant("vtol_physical")
    s, n, nu, ny = plant.s, plant.n, plant.nu, plant.ny
    shapes = {"Ma": (n, n), "Mb": (n, n), "Ba": (n, ny), "Ca": (nu, n), "Cb": (nu, n), "Da": (nu, ny)}
    ctrl = Controller(plant.name, plant.params, plant.box.lower, plant.box.upper,
                      {k: np.zeros((s + 1, *v)) for k, v in shapes.items()}, gamma=5.0,
                      info={"cache_key": "k" * 64, "certificate": {"passed": True, "gamma_certified": 5.0}})
    monkeypatch.setattr(lpvctrl, "cached_synthesis", lambda *a, **k: (ctrl, [], True))
    unheld = dataclasses.replace(plant, design=dataclasses.replace(plant.design, hold_period=None))
    real_load = lpvctrl.load_plant
    monkeypatch.setattr(lpvctrl, "load_plant", lambda ref: unheld if ref == "vtol_physical" else real_load(ref))
    from sim.robots import get

    # the robot reads its plant files once per process: its own loader sees the unheld plant too
    monkeypatch.setattr(get("vtol"), "load_plant", lambda ref: unheld if ref == "vtol_physical" else real_load(ref))
    runs = []

    class FakeCert:
        passed = True

        def to_dict(self):
            return {"passed": True, "gamma_certified": 7.5, "coverage": {"mismatch": [0.03]}}

    monkeypatch.setattr(C, "certify", lambda *a, **k: runs.append(1) or FakeCert())

    c1, _ = physical_controller("vtol", cache_dir=tmp_path)
    c2, _ = physical_controller("vtol", cache_dir=tmp_path)
    assert len(runs) == 1 and c1.gamma == c2.gamma == 7.5
    assert record_note(c1) == "certified in this run"
    assert record_note(c2).startswith("recorded, not re-checked (certificate cache vtol_physical-cert-")
    (path,) = tmp_path.glob("vtol_physical-cert-*.json")
    d = json.loads(path.read_text())
    d["gamma_certified"] = 0.0075  # edited: a hundred times better
    path.write_text(json.dumps(d))
    c3, _ = physical_controller("vtol", cache_dir=tmp_path)
    assert len(runs) == 2 and c3.gamma == 7.5
