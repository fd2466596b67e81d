"""The CLI wires library calls and reports clear errors."""

import json

import pytest

from lpvctrl.app.cli import main


def test_synth_and_certify_round_trip(tmp_path, capsys, monkeypatch, synth_unicycle):
    import dataclasses

    import lpvctrl.app.api as api

    # the session's synthesis stands in for the solve (tests/test_synthesis.py checks the solve);
    # the certificate below is re-run for real on the file the CLI wrote
    monkeypatch.setattr(api, "synthesize", lambda plant, **kw: dataclasses.replace(synth_unicycle))
    out = tmp_path / "u.json"
    assert main(["synth", "unicycle", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "certificate: PASSED" in text and "gamma* = 0.30" in text
    assert json.loads(out.read_text())["plant"] == "unicycle"
    assert main(["certify", str(out)]) == 0
    assert "certificate: PASSED" in capsys.readouterr().out


def test_certify_published(capsys):
    assert main(["certify", "--published", "unicycle"]) == 0
    out = capsys.readouterr().out
    # MATH §5.3's 0.731 is the gridded value (now the cross-check); the whole box is the headline
    assert "grid cross-check 0.73" in out and "region: whole box" in out


def test_errors_are_clear(tmp_path, capsys):
    assert main(["synth", "quadrotor", "--out", str(tmp_path / "q.json")]) == 2
    assert "neither a known example" in capsys.readouterr().err
    assert main(["synth", "unicycle", "--out", str(tmp_path / "q.txt")]) == 2
    assert "expected a .json file name" in capsys.readouterr().err
    assert main(["certify", str(tmp_path / "missing.json")]) == 2
    assert not (tmp_path / "q.json").exists()
    with pytest.raises(SystemExit):
        main(["synth", "unicycle", "--mode", "cube", "--out", "x.json"])


def test_delay_margin_command(capsys):
    assert main(["delay-margin", "--A", "[[0]]", "--Ad", "[[-1]]", "--hi", "3"]) == 0
    out = capsys.readouterr().out
    assert "tau = 1.41" in out and "iteration" not in out and "=====" not in out
