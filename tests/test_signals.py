"""Scheduling, switching and disturbance signals: closed forms, seeds, statistics, validation."""

import numpy as np
import pytest

from lpvctrl import signals
from lpvctrl.model.plantfile import load_plant


@pytest.mark.parametrize("make", [signals.paper_unicycle, signals.paper_vtol,
                                  lambda: signals.plant_schedule(load_plant("unicycle")),
                                  lambda: signals.plant_schedule(load_plant("vtol"))])
def test_paper_schedules_match_closed_forms_and_derivatives(make):
    sch = make()
    t = np.linspace(0.013, 20, 997)
    r, d = sch.sample(t)
    if sch.s == 2:
        assert np.allclose(r, np.c_[5 * np.sin(t), np.abs(np.cos(5 * t))], atol=1e-15)
    else:
        assert np.allclose(r[:, 0], np.sin(0.01 * t) ** 2, atol=1e-15)
    # central differences: error <= |f'''| e^2 / 6 + roundoff; keep away from |cos 5t| kinks
    e = 1e-5
    rp, _ = sch.sample(t + e)
    rm, _ = sch.sample(t - e)
    fd = (rp - rm) / (2 * e)
    ok = np.abs(np.cos(5 * t)) > 1e-3
    assert np.allclose(fd[ok], d[ok], atol=1e-6)
    assert np.array_equal(sch.rho(1.3), sch.sample([1.3])[0][0])  # scalar and vector paths agree


def test_schedule_check_against_box():
    uni = load_plant("unicycle")
    t = np.linspace(0, 10, 2001)
    signals.paper_unicycle().check(uni.box, t)  # inside, rates exactly at the bound 5
    with pytest.raises(ValueError, match=r"rho1.*leaves the box"):
        signals.constant_schedule([6.0, 0.5], ["rho1", "rho2"]).check(uni.box, t)
    fast = signals.schedule_from_functions(lambda t: np.array([np.sin(10 * t), 0.5]),
                                           lambda t: np.array([10 * np.cos(10 * t), 0.0]), ["rho1", "rho2"])
    with pytest.raises(ValueError, match=r"rate of 'rho1' exceeds"):
        fast.check(uni.box, t)
    with pytest.raises(ValueError, match="expected 2 parameters"):
        signals.paper_vtol().check(uni.box, t)


@pytest.mark.parametrize("m, probs", [(2, (0.5, 0.5)), (3, (0.33, 0.34, 0.33))])
def test_paper_switching_seeded_and_distributed_as_46_52(m, probs):
    a = signals.paper_switching(m, 0.1, 2000.0, rng=7)
    b = signals.paper_switching(m, 0.1, 2000.0, rng=np.random.default_rng(7))
    c = signals.paper_switching(m, 0.1, 2000.0, rng=8)
    assert np.array_equal(a.modes, b.modes) and np.array_equal(a.times, b.times)
    assert not np.array_equal(a.modes, c.modes)
    assert np.allclose(np.diff(a.times), 0.1)
    K = a.modes.size
    freq = np.bincount(a.modes, minlength=m) / K
    # binomial standard deviation sqrt(p(1-p)/K) ~ 0.0035; allow 5 sigma
    assert np.all(np.abs(freq - np.array(probs)) < 5 * np.sqrt(0.25 / K))
    # sigma holds between resampling instants (right-continuous)
    assert a.sigma(a.times[5]) == a.modes[5] and a.sigma(a.times[6] - 1e-9) == a.modes[5]


def test_dwell_and_explicit_switching():
    s1 = signals.dwell_switching(3, 0.7, 100.0, rng=3)
    s2 = signals.dwell_switching(3, 0.7, 100.0, rng=3)
    assert np.array_equal(s1.times, s2.times)
    assert np.diff(s1.times).min() >= 0.7
    assert np.all(s1.modes[1:] != s1.modes[:-1])
    ex = signals.explicit_switching([0, 1, 2.5], [1, 0, 1], m=2)
    assert list(ex.sigma(np.array([0, 0.99, 1.0, 2.49, 2.5, 9]))) == [1, 1, 0, 0, 1, 1]
    with pytest.raises(ValueError, match=r"indices in \[0, 1\]"):
        signals.explicit_switching([0, 1], [0, 2], m=2)
    with pytest.raises(ValueError, match="outside the family"):
        signals.explicit_switching([0, 1], [0, 2], m=3).check_family(2)


def test_disturbances_pulse_step_channels_agents():
    w = signals.pulse(0.5, 0.0, 5.0).bind(4, 5)
    vals = [float(w(t)[0, 0]) for t in (-1, 0, 4.999, 5.0, 7)]
    assert vals == [0.0, 0.5, 0.5, 0.0, 0.0]
    assert np.all(w(1.0) == 0.5)
    st = (signals.step(2.0, 1.0, channels=[1], agents=[0, 2])
          + signals.disturbance_function(np.sin, channels=0, agents=3)).bind(4, 2)
    v = st(2.0)
    expect = np.zeros((4, 2)); expect[[0, 2], 1] = 2.0; expect[3, 0] = np.sin(2.0)
    assert np.array_equal(v, expect)
    with pytest.raises(ValueError, match=r"channels.*nw = 2"):
        signals.step(1.0, channels=[2]).bind(4, 2)
    with pytest.raises(ValueError, match="agents"):
        signals.step(1.0, agents=[4]).bind(4, 2)


# ----------------------------------------------------------------------------- delay profiles (MATH §9.1)
def test_sampled_exchange_age_by_hand():
    ex = signals.SampledExchange(0.1, transport=0.03)
    # sends at 0, 0.1, 0.2, ...; arrivals 0.03 later; before the first arrival round -1 (sent at -0.1)
    t = np.array([0.0, 0.02, 0.03, 0.129, 0.13, 0.22, 0.25])
    np.testing.assert_allclose(ex.age(t), [0.1, 0.12, 0.03, 0.129, 0.03, 0.12, 0.05], atol=1e-15)
    np.testing.assert_allclose(ex.age([0.13], side="left"), [0.13], atol=1e-15)  # just before round 1 arrives
    assert ex.tau_bar_eff == pytest.approx(0.13)
    # P = 1, K = 2: rounds 0, 1 lost, 2 forced through, 3, 4 lost, 5 through, ...
    lossy = signals.SampledExchange(0.1, transport=0.03, packet_loss=1.0, max_losses=2)
    assert lossy.delivered(9).tolist() == [False, False, True] * 3
    np.testing.assert_allclose(lossy.age([0.1, 0.229, 0.24, 0.52, 0.529, 0.53]),
                               [0.2, 0.329, 0.04, 0.32, 0.329, 0.03], atol=1e-12)
    assert lossy.tau_bar_eff == pytest.approx(0.33)


def brute_age(send, arr, ok, t, t0, h):
    """Newest delivered send time arrived by t, one t at a time (independent of the vectorised age)."""
    out = []
    for ti in t:
        got = send[ok & (arr <= ti)]
        out.append(ti - max(t0 - h, got.max() if got.size else -np.inf))
    return np.array(out)


def test_sampled_exchange_streak_bound_and_supremum_over_a_long_run():
    h, K, J, tc = 0.05, 3, 0.02, 0.01
    ex = signals.SampledExchange(h, transport=tc, packet_loss=0.6, max_losses=K, jitter=J, seed=7)
    send, arr, ok = ex.rounds(400.0)
    lost_runs = np.diff(np.flatnonzero(np.concatenate([[True], ok, [True]]))) - 1
    assert lost_runs.max() == K  # never more than K in a row, and K is reached
    assert abs((~ok).mean() - 0.6 * (1 - 0.6 ** K) / (1 - 0.6 ** (K + 1))) < 0.03  # loss rate of the capped process
    # the supremum of the age is reached just before an arrival: left limits at every arrival
    sup = ex.age(np.sort(arr), side="left").max()
    bound = tc + J + (K + 1) * h
    assert ex.tau_bar_eff == pytest.approx(bound)
    assert sup < bound and sup > bound - 2e-3  # the bound is approached (a K-streak, then jitter near J)
    t = np.linspace(0.0, 400.0, 400001)
    a = ex.age(t)
    assert a.max() < bound and a.min() >= tc
    sub = t[:30000]  # 30 s, 600 rounds, one time at a time
    keep = send <= 31.0
    np.testing.assert_array_equal(ex.age(sub), brute_age(send[keep], arr[keep], ok[keep], sub, 0.0, h))


def test_sampled_exchange_seeded_prefix_consistent_and_validated():
    a = signals.SampledExchange(0.05, packet_loss=0.3, max_losses=2, jitter=0.01, seed=3)
    b = signals.SampledExchange(0.05, packet_loss=0.3, max_losses=2, jitter=0.01, seed=3)
    c = signals.SampledExchange(0.05, packet_loss=0.3, max_losses=2, jitter=0.01, seed=4)
    s1, a1, d1 = a.rounds(10.0)
    s2, a2, d2 = b.rounds(20.0)
    assert np.array_equal(a1, a2[:a1.size]) and np.array_equal(d1, d2[:d1.size])  # longer horizon, same rounds
    assert not np.array_equal(d1, c.rounds(10.0)[2])
    g = signals.SampledExchange(0.05, seed=np.random.default_rng(1))
    assert isinstance(g.seed, int) and g.as_dict()["seed"] == g.seed
    for kw, match in (({"period": 0.0}, "exchange.period"), ({"period": 0.1, "packet_loss": 0.2}, "max_losses"),
                      ({"period": 0.1, "jitter": -1.0}, "exchange.jitter"),
                      ({"period": 0.1, "packet_loss": 1.2, "max_losses": 1}, "packet_loss"),
                      ({"period": 0.1, "max_losses": 1.5}, "max_losses")):
        with pytest.raises(ValueError, match=match):
            signals.SampledExchange(**kw)
    plant_tc = signals.SampledExchange(0.1, transport=None)
    with pytest.raises(ValueError, match="bound"):
        plant_tc.tau_bar_eff


def test_sampled_exchange_plant_transport_and_other_profiles():
    from lpvctrl.model.plantfile import load_plant

    vt = load_plant("vtol")  # tau = 0.25 + 0.2 rho, tau_bar 0.45
    ex = signals.SampledExchange(0.2, transport=None)
    sch = signals.schedule_from_functions(lambda t: np.array([0.5]), lambda t: np.array([0.0]), ["rho"])
    # transport tau(0.5) = 0.35: at t = 1.0 round 3 (sent 0.6) arrived at 0.95, round 4 not yet
    assert ex.age([1.0], schedule=sch, plant_delay=vt.delay)[0] == pytest.approx(0.4)
    assert ex.bound(vt.delay) == pytest.approx(0.45 + 0.2)
    f = signals.FunctionDelay(lambda t: 0.1 * (t % 0.3), 0.03, "sawtooth")
    np.testing.assert_allclose(f.age([0.0, 0.15, 0.31]), [0.0, 0.015, 0.001], atol=1e-15)
    assert f.bound() == 0.03 and not f.rate_bounded
    with pytest.raises(ValueError, match="delay.fn"):
        signals.FunctionDelay(3.0, 1.0)
    with pytest.raises(ValueError, match="delay.tau"):
        signals.ConstantDelay(-0.1)
    off = signals.random_offsets(3, [0.5, 0.0], 0.25, 1.0, rng=2)
    assert off.values.shape == (5, 3, 2) and np.all(np.abs(off.values[..., 0]) <= 0.5) and np.all(off.values[..., 1] == 0)
    assert np.array_equal(off(0.3), off.values[1]) and np.array_equal(off(np.array([0.0, 0.99]))[1], off.values[3])
    assert np.array_equal(off.values, signals.random_offsets(3, [0.5, 0.0], 0.25, 1.0, rng=2).values)
