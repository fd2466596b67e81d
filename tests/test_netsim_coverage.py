"""A network run against its controller's certificate (lpvctrl.netsim.coverage): every run of
``lpvctrl simulate`` says what the certificate covers and whether the run stayed inside it, item
by item, and the certified gamma is compared with the run's gain only where it applies (inside,
from rest). The toy plant's controller is the session's one synthesis; the variants below change
its coverage record or the run so that each item is the only one outside."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from lpvctrl.netsim import network as netsim
from lpvctrl.netsim import signals
from lpvctrl.netsim.coverage import coverage_lines, coverage_summary, run_coverage


def _with_coverage(ctrl, **changes):
    """ctrl with its certificate's coverage record changed (what the verdict reads; the gains are the same)."""
    info = dict(ctrl.info)
    cert = dict(info["certificate"])
    cert["coverage"] = dict(cert["coverage"], **changes)
    info["certificate"] = cert
    return dataclasses.replace(ctrl, info=info)


def _run(plant, ctrl, **kw):
    """0.4 s of the three agents (2000 steps of the toy's 0.2 ms), w a pulse on [0, 0.2) s."""
    kw.setdefault("initial", "zero")
    return netsim.run(plant, ctrl, duration=0.4, seed=1, disturbance=signals.pulse(0.5, 0.0, 0.2), **kw)


@pytest.fixture(scope="module")
def base(toy, ctrl):
    return _run(toy, ctrl)


@pytest.fixture(scope="module")
def ctrl(synth_toy):
    c = synth_toy.controller
    assert c.info["certificate"]["passed"] and c.info["certificate"]["coverage"]["region"] == "whole box"
    return c


def test_a_run_inside_from_rest_is_bounded_by_the_certified_gamma(base, ctrl):
    res = base
    cv = run_coverage(res, ctrl)
    assert cv["certified"] and cv["inside"] and cv["left"] == []
    assert [i["name"] for i in cv["items"]] == ["box", "rates", "delay", "delay_rate", "mismatch", "eigenvalues",
                                                "hold", "model_error", "region"]
    assert cv["gamma"] == pytest.approx(ctrl.info["certificate"]["gamma_certified"])
    assert cv["bounded"] and not cv["exceeds"] and 0 < cv["gain"] <= cv["gamma"]
    text = "\n".join(coverage_lines(cv))
    assert "this run: inside the certificate" in text and f"<= gamma {cv['gamma']:.4g}" in text
    # the recorded schedule's range, read back from the run
    rmin, rmax = res.rho_common.min(), res.rho_common.max()
    assert f"rho1 in [{rmin:.4g}, {rmax:.4g}]" in text
    # the one line a figure carries
    assert coverage_summary(cv).endswith(f"this run inside it, from rest: ||z||/||w|| = {cv['gain']:.4g} <= gamma")


def test_a_random_initial_state_is_inside_but_not_bounded(toy, ctrl):
    cv = run_coverage(_run(toy, ctrl, initial="random"), ctrl)
    assert cv["inside"] and not cv["zero_initial"] and not cv["bounded"] and not cv["exceeds"]
    assert "not bounded by gamma" in coverage_lines(cv)[-1] and "initial state" in coverage_lines(cv)[-1]


def test_each_item_outside_is_named(base, ctrl):
    res = base
    # a coverage with a rate bound below the schedule's, a shorter delay, a narrower eigenvalue range
    rate = float(np.abs(np.diff(res.rho_common[:, 0]) / np.diff(res.t)).max())
    assert rate > 0.1
    cases = {"rates": {"rate": [rate / 2]}, "delay": {"tau_bar": float(res.tau.max()) / 2},
             "eigenvalues": {"lam_range": [0.0, 1.0]}, "region": {"region": "grid 5^1"},
             "box": {"upper": [float(res.rho_common.max()) / 2]}}
    for name, change in cases.items():
        cv = run_coverage(res, _with_coverage(ctrl, **change))
        assert cv["left"] == [name], (name, cv["left"])
        assert not cv["bounded"] and f"{name}: " in coverage_lines(cv)[2]
        assert coverage_summary(cv).endswith(f"this run OUTSIDE it ({name})")


def test_a_sampled_exchange_needs_an_any_rate_certificate(toy, ctrl):
    ex = signals.SampledExchange(period=0.01, transport=0.005, packet_loss=0.0, max_losses=0, jitter=0.0, seed=0)
    res = _run(toy, ctrl, delay=ex)
    assert run_coverage(res, ctrl)["left"] == ["delay_rate"]  # the synthesis's certificate: tau_dot = grad . rho_dot
    cv = run_coverage(res, _with_coverage(ctrl, delay_rate="any"))
    assert cv["inside"] and cv["bounded"]
    assert cv["gain"] <= cv["gamma"]  # the run's gain is then bounded by its gamma (the same gains here)


def test_mismatch_inside_its_bound_with_the_controllers_on_the_certified_rho(toy, ctrl):
    res = _run(toy, ctrl, rho_mismatch=[0.1], controller_rho="own")
    assert run_coverage(res, ctrl)["left"] == ["mismatch"]  # no mismatch certified
    assert run_coverage(res, _with_coverage(ctrl, mismatch=[0.2], controller_rho="own"))["inside"]
    assert run_coverage(res, _with_coverage(ctrl, mismatch=[0.05], controller_rho="own"))["left"] == ["mismatch"]
    # certified with the controllers on rho_bar: the run's controllers are on their own rho_i
    assert run_coverage(res, _with_coverage(ctrl, mismatch=[0.2], controller_rho="common"))["left"] == ["mismatch"]


def test_no_certificate_no_coverage_and_a_counterexample_is_flagged(base, ctrl):
    res = base
    bare = dataclasses.replace(ctrl, info={"source": "test"})
    cv = run_coverage(res, bare)
    assert not cv["certified"] and cv["gamma"] is None and not cv["bounded"]
    assert coverage_lines(cv)[0].startswith("certificate: none")
    assert coverage_summary(cv).startswith("no certificate")
    info = dict(ctrl.info)
    info["certificate"] = dict(info["certificate"], gamma_certified=res.gain / 2)  # a claim the run refutes
    cv = run_coverage(res, dataclasses.replace(ctrl, info=info))
    assert cv["inside"] and cv["bounded"] and cv["exceeds"] and "counterexample" in coverage_lines(cv)[-1]


def test_cli_exits_1_on_a_counterexample_and_keeps_the_run(toy, ctrl, tmp_path, capsys, monkeypatch):
    from lpvctrl.app.cli import main
    from lpvctrl.netsim import coverage

    f = tmp_path / "toy.json"
    ctrl.with_plant(toy).save(f)
    argv = ["simulate", str(Path(__file__).parent / "data" / "toy_scalar.toml"), "--controller", str(f),
            "--duration", "0.2", "--initial", "zero",
            "--disturbance", "pulse:0.5:0:0.1", "--quiet"]
    assert main(argv + ["--out", str(tmp_path / "a.npz")]) == 0
    assert "this run: inside the certificate" in capsys.readouterr().out
    real = coverage.run_coverage

    def refuted(res, c):  # the same verdict with gamma below the run's gain
        cv = real(res, c)
        return dict(cv, gamma=cv["gain"] / 2, exceeds=True)

    monkeypatch.setattr(coverage, "run_coverage", refuted)
    assert main(argv + ["--out", str(tmp_path / "b.npz")]) == 1
    assert "a counterexample" in capsys.readouterr().out and (tmp_path / "b.npz").is_file()


def test_the_rerun_recording_carries_the_verdict(toy, ctrl, tmp_path):
    import rerun.chunk as ch

    from lpvctrl.app.cli import main

    f = tmp_path / "toy.json"
    ctrl.with_plant(toy).save(f)
    rrd = tmp_path / "run.rrd"
    assert main(["simulate", str(Path(__file__).parent / "data" / "toy_scalar.toml"), "--controller", str(f),
                 "--duration", "0.1", "--out", str(tmp_path / "run.npz"), "--rerun", str(rrd), "--quiet"]) == 0
    texts = [c.to_record_batch().column("TextDocument:text").to_pylist()[0][0]
             for c in ch.RrdReader(str(rrd)).stream() if str(c.entity_path).lstrip("/") == "certificate"]
    assert len(texts) == 1
    assert texts[0].startswith("certificate: gamma ") and "this run: inside the certificate" in texts[0]
    assert texts[0].endswith("gain: w = 0, nothing to compare with gamma")  # no --disturbance


def test_a_run_of_the_published_gains_is_judged_by_their_certificate(tmp_path):
    """`lpvctrl simulate unicycle` (the published gains, the default): the gains are certified on
    the whole box before the verdict (the paper's 0.731, MATH §5.3, within the solver's 1 %), and the
    run inside it says so."""
    from lpvctrl.netsim.network import load_run, run_to_file

    res = run_to_file("unicycle", "published", tmp_path / "u.npz", duration=0.5, initial="zero",
                      disturbance="pulse")
    cv = load_run(tmp_path / "u.npz").meta["certificate_coverage"]
    assert cv == res.meta["certificate_coverage"]
    assert cv["certified"] and cv["record"] == "certified in this run"
    assert cv["gamma"] == pytest.approx(0.731, rel=0.01)
    assert cv["inside"] and cv["bounded"] and cv["gain"] <= cv["gamma"]
