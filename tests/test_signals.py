"""Scheduling, switching and disturbance signals: closed forms, seeds, statistics, validation."""

import numpy as np
import pytest

from lpvctrl import signals
from lpvctrl.model.plantfile import load_plant


@pytest.mark.parametrize("make", [signals.paper_unicycle, signals.paper_vtol])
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
