"""The fast routes of ``synthesize`` (issue 10, speed): certificate="claim" proves the synthesis's
own gamma on the whole box without a solver, certificate="fast" adds one small whole-box analysis
solve; both refuse the options they do not cover before any solve."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from lpvctrl.certify.fast import fast_certificate
from lpvctrl.synth import synthesize


@pytest.fixture(scope="module")
def vtol_unconditioned(vtol):
    return synthesize(vtol, condition=False, certificate="claim")


def test_claim_certificate_is_the_synthesis_gamma_proved_without_a_solver(vtol, vtol_unconditioned):
    """Without the conditioning pass the claim is gamma* itself; the certificate holds it on the
    whole box with the solver-free checks only, and the frozen peak (an independent computation)
    stays below it."""
    res = vtol_unconditioned
    c = res.certificate
    assert c.passed, c.summary()
    assert [k.name for k in c.checks] == ["synthesis_lmi", "lkf_transfer", "frozen_spectrum", "frozen_hinf"]
    assert res.controller.gamma == pytest.approx(res.gamma_star, rel=1e-12)
    assert c.gamma_certified == res.controller.gamma
    assert c.coverage.region == "whole box"
    assert c.checks[-1].data["peak"] <= res.controller.gamma
    assert res.controller.info["certificate_kind"] == "claim"
    assert "claimed, not conditioned" in res.summary()


def test_claim_certificate_rejects_a_controller_that_is_not_the_synthesised_one(vtol, vtol_unconditioned):
    """The LKF transfer re-derives Theta from the controller's own gains: a controller whose
    output gain is 30 % larger than the synthesised one is not covered by the synthesis's LKF."""
    ctrl = vtol_unconditioned.controller
    gains = {k: (1.3 * v if k == "Ca" else v) for k, v in ctrl.gains.items()}
    bad = dataclasses.replace(ctrl, gains=gains)
    c = fast_certificate(vtol, bad, vtol_unconditioned.values, tight=False)
    assert not c.passed
    assert not next(k for k in c.checks if k.name == "lkf_transfer").passed


def test_fast_certificate_tightens_the_claim_on_the_whole_box(vtol, vtol_unconditioned):
    """The reduced whole-box analysis gives a gamma no larger than the claim and no smaller than
    the frozen H-inf peak, re-checked by numpy (the check's own max eig)."""
    res = vtol_unconditioned
    c = fast_certificate(vtol, res.controller, res.values, tight=True)
    assert c.passed, c.summary()
    box = next(k for k in c.checks if k.name == "analysis_box")
    assert box.passed
    peak = c.checks[-1].data["peak"]
    assert peak <= c.gamma_certified <= res.controller.gamma * (1 + 1e-9)
    assert c.gamma_certified < 0.99 * res.controller.gamma  # it does tighten: 3.53 against 3.72


@pytest.mark.parametrize("opts, field", [({"mismatch": [0.1]}, "mismatch"), ({"delay_rate": "any"}, "delay_rate"),
                                          ({"certify_region": "grid"}, "certify_region")])
def test_fast_routes_refuse_what_they_do_not_cover_before_solving(vtol, monkeypatch, opts, field):
    import lpvctrl.synth.pipeline as pipeline

    monkeypatch.setattr(pipeline, "build_synthesis", lambda *a, **k: pytest.fail("built a problem"))
    for kind in ("fast", "claim"):
        with pytest.raises(ValueError, match=f"certificate '{kind}': needs .*{field}"):
            synthesize(vtol, certificate=kind, **opts)
    with pytest.raises(ValueError, match="certificate: expected 'full', 'fast' or 'claim', got 'quick'"):
        synthesize(vtol, certificate="quick")


def test_cli_synth_claim_writes_the_proved_gamma(tmp_path):
    from lpvctrl.app.cli import main

    out = tmp_path / "v.json"
    assert main(["synth", "unicycle", "--no-condition", "--certificate", "claim", "--quiet", "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["info"]["certificate_kind"] == "claim"
    assert d["gamma"] == pytest.approx(d["info"]["gamma_claimed"], rel=1e-12)
    assert d["info"]["certificate"]["passed"] is True
    assert np.isfinite(d["gamma"]) and d["gamma"] > 0


def test_examples_table_shows_the_claim_beside_the_certified_gamma(tmp_path, monkeypatch, synth_unicycle, synth_vtol):
    """The table's 'claimed' column is the synthesis's own gamma (info.gamma_claimed), not the
    certified guarantee it used to repeat."""
    import lpvctrl.synth.cache as cache
    from lpvctrl.app.api import examples_table

    ctrls = {"unicycle": synth_unicycle.controller, "vtol": synth_vtol.controller}
    monkeypatch.setattr(cache, "cached_synthesis", lambda name, *a, **k: (ctrls[name], [], True))
    table, _ = examples_table(out_dir=tmp_path, cache_dir=tmp_path / "cache", published=False, progress=False)
    for name, c in ctrls.items():
        row = next(ln for ln in table.splitlines() if ln.startswith(name)).split()
        star, claimed, certified = map(float, row[3:6])
        assert claimed == pytest.approx(c.info["gamma_claimed"], abs=1e-4)
        assert certified == pytest.approx(c.gamma, abs=1e-4) and certified < claimed
