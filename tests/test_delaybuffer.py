"""DelayBuffer against closed forms: exact cubics, interpolation error bounds, order, limits."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lpvctrl.netsim.delaybuffer import DelayBuffer


def _fill(buf, times, f, df=None):
    for t in times:
        buf.push(t, f(t), None if df is None else df(t))


def _sin(t):
    # 3 agents x 2 components of shifted sines: (3, 2)
    ph = np.arange(6).reshape(3, 2) * 0.3
    return np.sin(t + ph)


def _dsin(t):
    ph = np.arange(6).reshape(3, 2) * 0.3
    return np.cos(t + ph)


@settings(max_examples=40, deadline=None)
@given(coef=st.lists(st.floats(-3, 3), min_size=4, max_size=4),
       gaps=st.lists(st.floats(0.05, 0.3), min_size=6, max_size=12),
       frac=st.floats(0, 1), deriv=st.booleans())
def test_cubic_is_reproduced_exactly_on_any_spacing(coef, gaps, frac, deriv):
    # Both cubic Hermite and cubic Lagrange are exact on cubic polynomials.
    c = np.array(coef)
    f = lambda t: np.full((2, 1), np.polyval(c, t))
    df = lambda t: np.full((2, 1), np.polyval(np.polyder(c), t))
    times = np.concatenate([[0.0], np.cumsum(gaps)])
    buf = DelayBuffer(2, 1, history=10.0, dt=0.05)
    _fill(buf, times, f, df if deriv else None)
    tq = times[0] + frac * (times[-1] - times[0])
    scale = 1 + np.abs(c).sum() * (1 + times[-1]) ** 3
    assert np.allclose(buf.at(tq), f(tq), atol=1e-11 * scale, rtol=0)


@pytest.mark.parametrize("deriv", [True, False])
def test_error_bound_and_order_on_sine(deriv):
    # Error bounds for f = sin (|f''''| <= 1):
    #   cubic Hermite:  |e| <= h^4/384;   cubic Lagrange, 4 equispaced nodes: |e| <= h^4/24.
    bound = 1 / 384 if deriv else 1 / 24
    errs = []
    for h in (0.1, 0.05, 0.025):
        buf = DelayBuffer(3, 2, history=3.0, dt=h)
        times = np.arange(0, 2.0 + h / 2, h)
        _fill(buf, times, _sin, _dsin if deriv else None)
        tq = np.linspace(times[0], times[-1], 301)
        e = max(np.abs(buf.at(t) - _sin(t)).max() for t in tq)
        assert e <= bound * h**4 * 1.001
        errs.append(e)
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7), orders


def test_history_constant_and_function_and_no_mixing_across_t0():
    buf = DelayBuffer(1, 1, history=1.0, dt=0.1)
    buf.set_history(1.0)
    # solution with a kink at t0 = 0: 1 for t <= 0, 1 - t after (as for x' = -x(t-1))
    for t in np.arange(0, 0.45, 0.1):
        buf.push(t, [[1 - t]])
    assert buf.at(-0.3)[0, 0] == 1.0
    # a stencil mixing the history would not be exact on the linear piece
    for t in (0.01, 0.05, 0.15, 0.37):
        assert abs(buf.at(t)[0, 0] - (1 - t)) < 1e-14
    fbuf = DelayBuffer(2, 1, history=1.0, dt=0.1)
    fbuf.set_history(lambda t: np.array([[np.sin(t)], [2 * t]]))
    fbuf.push(0.0, [[0.0], [0.0]])
    assert np.allclose(fbuf.at(-0.7), [[np.sin(-0.7)], [-1.4]])


def test_ring_keeps_fixed_memory_and_errors_name_what_was_kept():
    h = 0.01
    buf = DelayBuffer(4, 3, history=0.2, dt=h)
    nbytes = buf._x.nbytes
    times = np.arange(0, 5.0, h)
    _fill(buf, times, lambda t: np.full((4, 3), t), lambda t: np.ones((4, 3)))
    assert buf._x.nbytes == nbytes
    assert buf.t_last - buf.t_oldest >= 0.2
    t = buf.t_last - 0.2
    assert np.allclose(buf.at(t), t)
    with pytest.raises(ValueError, match=r"older than the kept history.*kept for t in"):
        buf.at(1.0)
    with pytest.raises(ValueError, match=r"later than the last push"):
        buf.at(buf.t_last + 1e-3)


def test_at_rows_and_extrapolation():
    h = 0.05
    buf = DelayBuffer(3, 2, history=1.0, dt=h)
    _fill(buf, np.arange(0, 1.0, h), _sin, _dsin)
    t = 0.5123
    assert np.allclose(buf.at_rows(t, [2, 0]), buf.at(t)[[2, 0]])
    # continuing the last Hermite cubic one step ahead keeps O(h^4): bound from the
    # Hermite remainder with the node product |s^2 (s-1)^2| <= 4 at s = 2 -> 4 h^4/24
    te = buf.t_last + h
    assert np.abs(buf.at(te, extrapolate=h) - _sin(te)).max() <= 4 * h**4 / 24
    with pytest.raises(ValueError, match="extrapolation allowed"):
        buf.at(buf.t_last + 2 * h, extrapolate=h)


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="n_agents"):
        DelayBuffer(0, 1, 1.0, 0.1)
    with pytest.raises(ValueError, match="history"):
        DelayBuffer(1, 1, -1.0, 0.1)
    buf = DelayBuffer(2, 2, 1.0, 0.1)
    with pytest.raises(ValueError, match=r"X: expected shape \(2, 2\)"):
        buf.push(0.0, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="before any data"):
        buf.at(0.0)
    buf.push(0.0, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="strictly increasing"):
        buf.push(0.0, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="dX"):
        buf.push(0.1, np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="history: must be set before"):
        buf.set_history(0.0)
