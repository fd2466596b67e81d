"""`lpvctrl synth FILE` takes the plant file's [design] hold_period, hold_iter and model_error (the
robots' physical controllers did; the command recorded the hold and certified the continuous-time
loop), and --hold / --hold-iter override them."""

from __future__ import annotations

import json
import os
import re

import pytest

import lpvctrl
from lpvctrl.app.cli import main

TOY_HOLD = os.path.join(os.path.dirname(__file__), "data", "toy_hold.toml")


def test_synth_file_designs_for_the_files_hold_and_certifies_its_model_error(tmp_path, capsys):
    from lpvctrl.certify import hold_certificate
    from lpvctrl.model.controller import load_controller

    out = tmp_path / "held.json"
    assert main(["synth", TOY_HOLD, "--out", str(out), "--quiet"]) == 0
    said = capsys.readouterr().out
    assert "hold_period = 0.05 s" in said and "model_error = 0.05 (state)" in said
    ctrl = load_controller(out)
    cov = ctrl.info["coverage"]
    assert ctrl.info["hold"] == 0.05 and cov["hold"] == 0.05
    assert cov["model_error"]["size"] == 0.05 and cov["model_error"]["on"] == "state"
    assert ctrl.gamma == pytest.approx(ctrl.info["certificate"]["gamma_certified"])
    # a second computation: the held-loop certificate of the saved controller without the model
    # error holds at a gamma no larger (the error channel only adds uncertainty)
    plant = lpvctrl.load_plant(TOY_HOLD)
    bare = hold_certificate(plant, ctrl, 0.05)
    assert bare.passed and bare.coverage.model_error is None
    assert bare.gamma_certified <= ctrl.gamma * (1 + 1e-6)


def test_hold_none_gives_a_continuous_time_controller_and_says_the_model_error_is_not_covered(tmp_path, capsys):
    out = tmp_path / "continuous.json"
    assert main(["synth", TOY_HOLD, "--out", str(out), "--quiet", "--hold", "none"]) == 0
    said = capsys.readouterr().out
    assert "design.model_error = 0.05 (state): not certified" in said
    info = json.loads(out.read_text())["info"]
    assert info.get("hold") is None and not info["coverage"].get("hold")  # 0: u continuous
    assert info["coverage"].get("model_error") is None


@pytest.mark.parametrize("flags, pattern", [
    (["--hold", "0"], r"--hold: expected a control period > 0 in seconds or 'none', got '0'"),
    (["--hold", "fast"], r"--hold: expected a control period > 0 in seconds or 'none', got 'fast'"),
    (["--hold", "none", "--hold-iter", "2"], r"--hold-iter: only with a hold"),
    (["--delay-rate", "grad"], r"hold T_c = 0\.05 s \(--hold or the plant file's design\.hold_period\): the held-loop "
                               r"certificate .* needs --delay-rate any, got 'grad' \(--hold none"),
])
def test_hold_flags_are_checked_before_any_solve(flags, pattern, tmp_path, capsys):
    out = tmp_path / "c.json"
    assert main(["synth", TOY_HOLD, "--out", str(out), "--quiet", *flags]) == 2
    err = capsys.readouterr().err
    assert re.search(pattern, err), err
    assert "synthesis:" not in err and not out.exists()
