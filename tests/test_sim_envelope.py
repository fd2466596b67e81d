"""The physics loop's sampled exchange and envelope monitor, against known answers (no MuJoCo)."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lpvctrl
from sim.envelope import EnvelopeMonitor, coverage_of
from sim.exchange import PhysicsExchange, exchange_profile, tau_bar_physics

DT = 0.01


def drive(profile, seconds=3.0, tau_c=None):
    """Tick the exchange with x = t (so the held value says which round is in use)."""
    ex = PhysicsExchange(profile, DT, seconds, 2, 1)
    T = int(round(seconds / DT)) + 1
    ages, held, sup = np.zeros(T), np.zeros(T), np.zeros(T)
    for k in range(T):
        t = k * DT
        x, a = ex.step(t, np.full((2, 1), t), tau_c)
        ages[k], held[k], sup[k] = a, x[0, 0], ex.last_age_sup
    return np.arange(T) * DT, ages, held, sup, ex


@pytest.mark.parametrize("args", [(0.05, 0.02, 0.0, 0, 0.0, 0), (0.05, 0.02, 0.3, 2, 0.0, 1),
                                  (0.05, 0.02, 0.4, 3, 0.013, 5), (0.03, 0.0, 0.0, 0, 0.0, 0)])
def test_exchange_age_is_the_network_simulators_age(args):
    """Tick by tick, the age equals SampledExchange.age (a vectorised, independent computation of
    the same rounds; arrivals that land on a tick count at that tick), and the held state is the
    one sent at t - age (round -1, the zero history, before the first arrival)."""
    prof = exchange_profile(*args)
    t, ages, held, sup, ex = drive(prof)
    ref = prof.age(t + 1e-9) - 1e-9
    np.testing.assert_allclose(ages, ref, atol=1e-12)
    sent = t - ages
    np.testing.assert_allclose(held, np.where(sent >= 0, sent, 0.0), atol=1e-12)
    assert sup.max() <= tau_bar_physics(prof, DT) + 1e-12
    assert ex.sent == int(round(3.0 / prof.period)) + 1


def test_exchange_worst_case_reaches_the_bound_exactly():
    """P = 0.99 with at most K = 2 losses in a row: (almost) every third round gets through, so
    just before each arrival the sample in use is (K + 1) h_s + tau_c old: tau_bar_eff, exactly
    (arrivals land on ticks, so the extra control period of tau_bar_physics is not used)."""
    prof = exchange_profile(0.05, 0.02, 0.99, 2, 0.0, 3)
    t, ages, held, sup, ex = drive(prof, seconds=5.0)
    assert prof.tau_bar_eff == pytest.approx(0.17)
    assert sup.max() == pytest.approx(0.17, abs=1e-12)
    assert ages.max() == pytest.approx(0.17 - DT, abs=1e-12)
    assert ex.lost >= 0.6 * ex.sent
    # no streak longer than K = 2: the age never exceeds the bound
    assert np.all(sup <= 0.17 + 1e-12)


def test_exchange_transport_from_the_plant_and_errors():
    """transport=None: each round's delay is the tau_c passed when it is sent."""
    prof = exchange_profile(0.05, None)
    ex = PhysicsExchange(prof, DT, 1.0, 1, 1)
    ages = [ex.step(k * DT, np.array([[k * DT]]), 0.03)[1] for k in range(20)]
    assert ages[3] == pytest.approx(0.03)  # round 0 arrives at 0.03: age at 0.03 is 0.03
    assert ages[2] == pytest.approx(0.02 + 0.05)  # before it: round -1, sent at -0.05
    assert ages[8] == pytest.approx(0.03)  # round 1 (sent 0.05) arrives at 0.08
    with pytest.raises(ValueError, match="transport"):
        PhysicsExchange(prof, DT, 1.0, 1, 1).step(0.0, np.zeros((1, 1)), None)
    with pytest.raises(ValueError, match="multiple of the control period"):
        PhysicsExchange(exchange_profile(0.015, 0.0), DT, 1.0, 1, 1)
    with pytest.raises(ValueError, match="max_losses"):
        exchange_profile(0.05, 0.0, packet_loss=0.1, max_losses=0)


def _cov(**kw):
    cov = {"box": {"names": ["a"], "lower": [0.0], "upper": [1.0]}, "rate": [0.5], "tau_bar": 0.1,
           "delay_rate": 0.0, "mismatch": [0.0], "mismatch_in": "plant and controller", "lam_range": [0, 2],
           "network": "any N", "gamma": 1.0}
    cov.update(kw)
    return cov


def run_monitor(cov, rho_fn, ctrl_fn, bar_fn, age_fn, T=101):
    m = EnvelopeMonitor(cov, DT)
    for k in range(T):
        t = k * DT
        m.update(t, rho_fn(t), ctrl_fn(t), bar_fn(t), age_fn(t))
    return m


def test_monitor_sawtooth_age_needs_any_delay_rate():
    """The age of a sampled exchange rises with slope 1: outside a tau' = 0 certificate from the
    first rise, inside one for any delay rate; the age bound itself is checked separately."""
    saw = lambda t: 0.02 + (int(round(t / DT)) % 5) * DT  # noqa: E731  (drops every 0.05 s)
    flat = lambda t: np.array([[0.5], [0.5]])  # noqa: E731
    bar = lambda t: np.array([0.5])  # noqa: E731
    m = run_monitor(_cov(), flat, flat, bar, saw)
    rep = m.report()
    assert not rep["inside"] and rep["left"] == ["age_rate"]
    assert rep["quantities"]["age_rate"]["max"] == pytest.approx(1.0)
    assert rep["quantities"]["age_rate"]["worst_excess"] == pytest.approx(1.0)
    assert rep["first_exit"] == pytest.approx(DT)
    # the sawtooth drops at multiples of 0.05: those periods (and t = 0) are inside
    assert rep["fraction_inside"] == pytest.approx(1 - 80 / 101)
    rep = run_monitor(_cov(delay_rate="inf"), flat, flat, bar, saw).report()
    assert rep["inside"] and rep["fraction_inside"] == 1.0
    assert rep["quantities"]["age"]["max"] == pytest.approx(0.02 + 0.04, abs=1e-9)
    rep = run_monitor(_cov(delay_rate="inf", tau_bar=0.05), flat, flat, bar, saw).report()
    assert rep["left"] == ["age"] and rep["quantities"]["age"]["worst_excess"] == pytest.approx(0.01, abs=1e-9)
    json.dumps(rep, allow_nan=False)  # JSON-safe: inf is written as "inf"


def test_monitor_box_rate_and_mismatch_known_answers():
    """rho_bar = 1.2 t leaves [0, 1] at t = 1/1.2 and its rate 1.2 > 0.5 throughout; agent 1's
    plant runs 0.1 above rho_bar: inside a delta_bar = 0.1 certificate, outside 0.05; with its
    controller on rho_bar the controller mismatch is 0, on its own rho_i it is 0.1."""
    bar = lambda t: np.array([1.2 * t])  # noqa: E731
    plant = lambda t: np.array([[1.2 * t], [1.2 * t + 0.1]])  # noqa: E731
    common = lambda t: np.array([[1.2 * t], [1.2 * t]])  # noqa: E731
    age = lambda t: 0.05  # noqa: E731
    cov = _cov(rate=["inf"], mismatch=[0.1], mismatch_in="plant")
    rep = run_monitor(cov, plant, common, bar, age).report()
    q = rep["quantities"]
    assert set(rep["left"]) == {"rho_bar[a]", "rho[a]"}
    assert q["rho_bar[a]"]["t_worst_violation"] == pytest.approx(1.0)  # furthest out at the end
    assert q["rho_bar[a]"]["fraction_inside"] == pytest.approx(84 / 101)  # 1.2 t <= 1 for t <= 0.83
    assert q["mismatch[a]"]["max"] == pytest.approx(0.1) and q["mismatch[a]"]["inside"]
    assert q["rho_rate[a]"]["bound"] == "inf"  # no rate bound on the mismatch (MATH 9.3)
    rep = run_monitor(_cov(mismatch=[0.05], mismatch_in="plant"), plant, common, bar, age).report()
    assert {"rho_bar_rate[a]", "mismatch[a]"} <= set(rep["left"])
    assert rep["quantities"]["rho_bar_rate[a]"]["max"] == pytest.approx(1.2)
    rep = run_monitor(_cov(rate=["inf"], mismatch=[0.1], mismatch_in="plant"), plant, plant, bar, age).report()
    assert "controller_mismatch[a]" in rep["left"]
    assert rep["quantities"]["controller_mismatch[a]"]["max"] == pytest.approx(0.1)
    ser = run_monitor(cov, plant, common, bar, age).series()
    assert ser["violations"].shape == (101, len(ser["names"])) and ser["rho"].shape == (101, 2, 1)
    assert not ser["inside"][-1] and ser["inside"][0]


def test_coverage_from_plant_file_and_from_the_certificates_record():
    plant = lpvctrl.load_plant("vtol")
    ctrl = lpvctrl.published_controller("vtol")
    cov = coverage_of(ctrl, plant)
    assert cov["delay_rate"] == pytest.approx(0.2 * 0.02) and cov["tau_bar"] == 0.45
    assert cov["mismatch"] == [0.0] and cov["rate"] == [0.02]
    record = {"params": ["rho"], "lower": [0.6], "upper": [0.76], "rate": ["inf"], "tau_bar": 0.55,
              "delay_rate": "any", "tau_dot_max": None, "mismatch": [0.03], "controller_rho": "common",
              "lam_range": [0.0, 2.0], "region": "whole box", "family": "any N, any switching in the family"}

    class Ctrl:
        gamma = 3.3
        info = {"certificate": {"gamma_certified": 3.2, "coverage": record}}

    cov = coverage_of(Ctrl(), plant)
    assert cov["delay_rate"] == float("inf") and cov["rate"] == [float("inf")]
    assert cov["mismatch"] == [0.03] and cov["mismatch_in"] == "plant"
    assert cov["box"]["lower"] == [0.6] and cov["gamma"] == 3.2 and cov["region"] == "whole box"
