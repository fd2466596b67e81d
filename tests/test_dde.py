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
