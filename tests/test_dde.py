"""Characteristic roots and frequency sweeps against closed forms."""

import numpy as np
import pytest
from scipy.special import lambertw

from lpvctrl.certify.dde import characteristic_roots, hinf_sweep, spectral_abscissa
from lpvctrl.model.modal import open_loop_delay_system


@pytest.mark.parametrize("tau", [0.3, 1.0, 2.0])
def test_scalar_roots_are_lambert_w(tau):
    """s + e^{-s tau} = 0 has roots W_k(-tau)/tau; the rightmost is the principal branch."""
    roots = characteristic_roots([[0.0]], [[-1.0]], tau, M=30)
    right = roots[np.argmax(roots.real)]
    exact = complex(lambertw(-tau, 0)) / tau
    assert abs(right.real - exact.real) < 1e-9 and abs(abs(right.imag) - abs(exact.imag)) < 1e-9


def test_stability_boundary_pi_over_two():
    """x' = -x(t - tau) is stable iff tau < pi/2; at pi/2 the roots are +-i exactly."""
    assert spectral_abscissa([[0.0]], [[-1.0]], np.pi / 2 - 0.05) < 0
    assert spectral_abscissa([[0.0]], [[-1.0]], np.pi / 2 + 0.05) > 0
    r = characteristic_roots([[0.0]], [[-1.0]], np.pi / 2, M=30)
    top = r[np.argmax(r.real)]
    assert abs(top.real) < 1e-10 and abs(abs(top.imag) - 1) < 1e-10


def test_zero_delay_is_eig_of_sum():
    A1 = np.array([[0.0, 1.0], [-2.0, -3.0]])
    A2 = np.array([[0.0, 0.0], [0.5, 0.0]])
    np.testing.assert_allclose(np.sort_complex(characteristic_roots(A1, A2, 0.0)), np.sort_complex(np.linalg.eigvals(A1 + A2)))


def test_hinf_first_order_lag_closed_form():
    """G(s) = 1/(s + 1) (no delay term) has peak 1 at w = 0; G = e^{-s tau}/(s + 2): peak 1/2."""
    cl = open_loop_delay_system([[-1.0]], [[0.0]], B=[[1.0]], C=[[1.0]])
    peak, w = hinf_sweep(cl, 0.5)
    assert peak == pytest.approx(1.0, abs=1e-12) and w == 0.0
    cl2 = open_loop_delay_system([[-2.0]], [[0.0]], B=[[1.0]], C=[[0.0]], Cd=[[1.0]])
    assert hinf_sweep(cl2, 0.7)[0] == pytest.approx(0.5, abs=1e-12)


def _closed_form_gain(w):
    """|G(jw)| for x' = -x(t - 1.5) + w, z = x + w: G(s) = 1 + 1/(s + e^{-1.5 s}). With
    c = cos 1.5w and q = w - sin 1.5w, s + e^{-1.5s} at s = jw is c + jq, so
    |G|^2 = ((1 + c)^2 + q^2) / (c^2 + q^2)."""
    c, q = np.cos(1.5 * w), w - np.sin(1.5 * w)
    return np.sqrt(((1 + c) ** 2 + q ** 2) / (c ** 2 + q ** 2))


def test_hinf_sweep_refines_a_narrow_resonance():
    """The resonance near w = 1.032 is narrower than the log grid: the raw sweep reads 25.67,
    the refined peak must match the closed form's maximum (25.9077) to 1e-7 relative."""
    from scipy.optimize import minimize_scalar

    cl = open_loop_delay_system([[0.0]], [[-1.0]], B=[[1.0]], C=[[1.0]], D=[[1.0]])
    raw, _ = hinf_sweep(cl, 1.5, refine=False)
    assert raw < 25.7  # the grid misses the top: the reason for refining
    w = np.linspace(0.0, 20.0, 2_000_001)  # independent: dense evaluation of the closed form, then polish
    k = int(np.argmax(_closed_form_gain(w)))
    res = minimize_scalar(lambda x: -_closed_form_gain(x), bounds=(w[k - 1], w[k + 1]), method="bounded",
                          options={"xatol": 1e-12})
    exact, w_exact = -res.fun, res.x
    assert exact == pytest.approx(25.907, abs=1e-3)
    peak, w_peak = hinf_sweep(cl, 1.5)
    assert peak == pytest.approx(exact, rel=1e-7)
    assert w_peak == pytest.approx(w_exact, rel=1e-5)
    assert _closed_form_gain(np.array([w_peak]))[0] == pytest.approx(peak, rel=1e-12)  # the sweep's G is the closed form


def test_batched_abscissa_matches_one_by_one():
    """The batched generator gives the loop-by-loop abscissae, tau = 0 rows included, and the
    scalar x' = -x(t - tau) crosses zero at pi/2 in the batch as well."""
    from lpvctrl.certify.dde import spectral_abscissa_many

    rng = np.random.default_rng(0)
    A1 = rng.standard_normal((7, 3, 3)) - 2 * np.eye(3)
    A2 = 0.5 * rng.standard_normal((7, 3, 3))
    taus = np.array([0.0, 0.1, 0.3, 0.5, 1.0, 0.0, 2.0])
    want = [spectral_abscissa(a, b, t) for a, b, t in zip(A1, A2, taus)]
    np.testing.assert_allclose(spectral_abscissa_many(A1, A2, taus), want, rtol=1e-10, atol=1e-12)
    s = spectral_abscissa_many(np.zeros((2, 1, 1)), -np.ones((2, 1, 1)), np.array([np.pi / 2 - 0.05, np.pi / 2 + 0.05]))
    assert s[0] < 0 < s[1]


def _full_collocation(A1, A2, tau, M):
    """The textbook collocation of every coordinate (d (M + 1) rows), written out independently."""
    from lpvctrl.certify.dde import cheb

    d = A1.shape[0]
    _, Dm = cheb(M)
    G = np.kron(Dm * (2.0 / tau), np.eye(d))
    G[:d, :] = 0.0
    G[:d, :d] = A1
    G[:d, M * d:] = A2
    return np.linalg.eigvals(G)


def test_reduced_generator_keeps_every_root_of_the_full_collocation():
    """A2 of rank 2 on 6 states (as in the closed loops, where only the controller states are
    exchanged): the reduced generator has d + r M = 38 roots instead of 102, each of them a root
    of the full collocation, the rightmost ones equal; the batch with two different row spaces
    (their union is the basis) agrees with the one-by-one values."""
    from lpvctrl.certify.dde import spectral_abscissa_many

    rng = np.random.default_rng(3)
    d, M, tau = 6, 16, 0.7
    A1 = rng.standard_normal((d, d)) - 3 * np.eye(d)
    A2 = rng.standard_normal((d, 2)) @ rng.standard_normal((2, d))
    red = characteristic_roots(A1, A2, tau, M)
    full = _full_collocation(A1, A2, tau, M)
    assert red.shape == (d + 2 * M,) and full.shape == (d * (M + 1),)
    dist = np.abs(red[:, None] - full[None, :]).min(axis=1)
    assert np.all(dist <= 1e-6 * np.maximum(1.0, np.abs(red)))
    top = lambda r: np.sort_complex(r[np.argsort(-r.real)[:4]])  # noqa: E731
    np.testing.assert_allclose(top(red), top(full), rtol=1e-8)
    A2b = rng.standard_normal((d, 1)) @ rng.standard_normal((1, d))
    A1s, A2s = np.stack([A1, A1 + 0.1]), np.stack([A2, A2b])
    want = [float(np.max(_full_collocation(a, b, tau, M).real)) for a, b in zip(A1s, A2s)]
    np.testing.assert_allclose(spectral_abscissa_many(A1s, A2s, np.array([tau, tau]), M), want, rtol=1e-8, atol=1e-10)
