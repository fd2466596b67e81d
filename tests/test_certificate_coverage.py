"""Every certificate and controller file says what its gamma covers (issue 9 item 1)."""

import json
import math

import numpy as np
import pytest

import lpvctrl
from lpvctrl.app.cli import main
from lpvctrl.certify.certificate import Coverage, coverage_for


def test_coverage_round_trip_with_inf(unicycle):
    import dataclasses

    box = dataclasses.replace(unicycle.box, rate=np.array([np.inf, 5.0]))
    p = dataclasses.replace(unicycle, box=box)
    cov = coverage_for(p, delay_rate="any", mismatch=[0.5, 0.0], controller_rho="common", region="whole box")
    d = json.loads(json.dumps(cov.to_dict()))  # strict JSON: inf travels as "inf"
    assert d["rate"][0] == "inf"
    back = Coverage.from_dict(d)
    assert back == cov and math.isinf(back.rate[0])
    text = "\n".join(cov.lines())
    for needle in ("rho1 in [-5, 5]", "inf (no bound)", "any rate", "|rho1_i - rho1_bar| <= 0.5", "rho_bar",
                   "any N, any switching in the family", "region: whole box"):
        assert needle in text, needle


def test_coverage_of_the_default_certificate(unicycle):
    cov = coverage_for(unicycle)
    assert cov.tau_dot_max == pytest.approx(0.45)  # 0.09 * 5
    assert cov.mismatch == (0.0, 0.0) and "none (one common rho)" in "\n".join(cov.lines())


def test_synthesised_controller_records_its_coverage(synth_unicycle, tmp_path):
    ctrl = synth_unicycle.controller
    f = ctrl.save(tmp_path / "u.json")
    info = json.loads(f.read_text())["info"]
    cov = Coverage.from_dict(info["coverage"])
    assert cov.region == "whole box" and cov.delay_rate == "grad"
    assert info["gamma_grid"] == pytest.approx(synth_unicycle.certificate.gamma_grid)
    assert json.loads(f.read_text())["gamma"] == pytest.approx(synth_unicycle.certificate.gamma_certified)
    summary = synth_unicycle.certificate.summary()
    assert "covers: box: rho1 in [-5, 5]" in summary and "region: whole box" in summary


def test_cli_certify_options_on_a_small_plant(synth_toy, toy, tmp_path, capsys):
    """The same command line as below on the one-state plant of tests/data (seconds instead of
    minutes): gamma(dbar), the largest dbar at --at-gamma (a bisection of whole-box analyses),
    the coverage lines, and bad options as one line with exit 2."""
    f = synth_toy.controller.with_plant(toy).save(tmp_path / "t.json")
    assert main(["certify", str(f), "--delay-rate", "any", "--mismatch", "0.5", "--at-gamma", "1.5"]) == 0
    out = capsys.readouterr().out
    assert "any rate" in out and "|rho1_i - rho1_bar| <= 0.5" in out
    assert "mismatch (rho1 0.5;" in out and "gamma(dbar) = " in out
    g_nominal = float(out.split("(nominal ")[1].split(")")[0])
    g_dbar = float(out.split("gamma(dbar) = ")[1].split()[0])
    assert g_dbar >= g_nominal * (1 - 0.03)  # a mismatch cannot certify less than none (solver accuracy)
    assert "largest mismatch certified at gamma 1.5000: dbar = rho1 " in out
    dbar = float(out.split("dbar = rho1 ")[1].split()[0])
    assert dbar > 0.5 and g_dbar < 1.5  # 0.5 is certified below 1.5, so the largest dbar exceeds it
    for bad, msg in ((["--delay-rate", "2"], "--delay-rate: expected"), (["--mismatch", "1,2"], "--mismatch: expected 1"),
                     (["--mismatch", "a"], "--mismatch: expected"), (["--at-gamma", "1"], "--at-gamma: needs --mismatch")):
        assert main(["certify", str(f), *bad]) == 2
        assert msg in capsys.readouterr().err


@pytest.mark.slow
def test_cli_certify_options(synth_unicycle, tmp_path, capsys):
    """--delay-rate any and --mismatch on a saved controller: gamma(dbar), the largest dbar at
    --at-gamma, and the coverage lines; bad options are one line and exit 2 (the unicycle: 112 s;
    the small plant's version above runs in the default suite)."""
    from lpvctrl.model.plantfile import load_plant

    # a controller file as `lpvctrl synth` writes it: carrying its plant (certify refuses one without)
    f = synth_unicycle.controller.with_plant(load_plant("unicycle")).save(tmp_path / "u.json")
    assert main(["certify", str(f), "--delay-rate", "any", "--mismatch", "0.5,0", "--at-gamma", "0.6"]) == 0
    out = capsys.readouterr().out
    assert "any rate" in out and "|rho1_i - rho1_bar| <= 0.5" in out
    assert "mismatch (rho1 0.5, rho2 0;" in out and "gamma(dbar) = 0." in out
    assert "largest mismatch certified at gamma 0.6000: dbar = rho1 " in out
    for bad, msg in ((["--delay-rate", "2"], "--delay-rate: expected"), (["--mismatch", "1"], "--mismatch: expected 2"),
                     (["--mismatch", "a,b"], "--mismatch: expected"), (["--at-gamma", "1"], "--at-gamma: needs --mismatch")):
        assert main(["certify", str(f), *bad]) == 2
        assert msg in capsys.readouterr().err
