"""The one synthesis cache also keeps a controller's certificates under options its synthesis does
not take (lpvctrl.synth.cache.cached_certificate; sim's physical controllers use it): solved once,
read back while its hash matches, certified again when edited, and keyed by the options."""

from __future__ import annotations

import json

import pytest


def test_cached_certificate_solves_once_and_rechecks_an_edited_file(toy, synth_toy, tmp_path, monkeypatch):
    import lpvctrl.certify.certificate as C
    from lpvctrl.synth.cache import cached_certificate, certificate_sha256

    ctrl = synth_toy.controller.with_plant(toy)
    runs = []
    real = C.certify

    def certify(*a, **k):
        runs.append(k)
        return real(*a, **k)

    monkeypatch.setattr(C, "certify", certify)
    opts = {"delay_rate": "grad", "region": "box", "mismatch": [0.01], "controller_rho": "common"}
    c1, note1 = cached_certificate("toy_scalar", toy, ctrl, opts, tmp_path)
    c2, note2 = cached_certificate("toy_scalar", toy, ctrl, opts, tmp_path)
    assert len(runs) == 1 and note1 == "certified in this run" and note2.startswith("recorded, not re-checked")
    assert runs[0]["mismatch"] == [0.01] and runs[0]["gamma_claim"] is None  # the options reach certify
    assert c1["passed"] is True and c1["options"] == opts
    assert all(c1[k] == c2[k] for k in ("key", "sha256", "gamma_certified", "passed"))  # c2 read from the file
    assert c1["coverage"]["mismatch"] == pytest.approx([0.01])  # the certificate covers what was asked
    # with a plant-side mismatch the whole-box gamma cannot be below the nominal certificate's
    assert c1["gamma_certified"] >= ctrl.info["certificate"]["gamma_certified"] * (1 - 1e-6)
    (path,) = tmp_path.glob("toy_scalar-cert-*.json")
    d = json.loads(path.read_text())
    assert d["sha256"] == certificate_sha256(d)
    d["gamma_certified"] /= 100  # edited: a hundred times better
    path.write_text(json.dumps(d))
    c3, note3 = cached_certificate("toy_scalar", toy, ctrl, opts, tmp_path)
    assert len(runs) == 2 and note3 == "certified in this run" and c3["gamma_certified"] == c1["gamma_certified"]
    # other options are another entry (the key covers them)
    cached_certificate("toy_scalar", toy, ctrl, dict(opts, mismatch=[0.02]), tmp_path)
    assert len(runs) == 3 and len(list(tmp_path.glob("toy_scalar-cert-*.json"))) == 2
