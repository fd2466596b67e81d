"""MATH §9.3 against a brute-force computation: the N = 2 network as one delay system whose two
agents schedule on independently gridded rho1 (a second, centralised analysis)."""

import numpy as np
import pytest

from lpvctrl.certify.dde import hinf_sweep
from lpvctrl.lmi.analysis import analyze, analyze_controller
from lpvctrl.model.modal import ClosedLoop, closed_loop

P2 = np.array([[1.0, -1.0], [-1.0, 1.0]])  # the N = 2 normalised Laplacian, eigenvalues {0, 2}


def network_loop(plant, ctrl, rhos, P=P2) -> ClosedLoop:
    """The N-agent closed loop with agent i's plant AND controller on rhos[i] (controller_rho="own").

    Agent i's rows are its modal blocks split into the decentralised part (lam = 0) and the
    interconnected part (the lam-coefficient), placed as delta_ik a_i + P_ik b_i: the network
    matrix I (x) a + P (x) b, row by row with each agent's own rho."""
    N = len(rhos)
    mats = {}
    for key in ("A1", "A2", "B", "C1", "C2", "D"):
        rows = []
        for i, r in enumerate(rhos):
            g = ctrl.at(r)
            a = getattr(closed_loop(plant, g, r, 0.0), key)
            b = getattr(closed_loop(plant, g, r, 1.0), key) - a
            rows.append(np.hstack([(1.0 if i == k else 0.0) * a + P[i, k] * b for k in range(N)]))
        mats[key] = np.vstack(rows)
    return ClosedLoop(**mats)


def test_network_loop_is_the_modal_loop_without_mismatch(unicycle, synth_unicycle):
    """With equal rho the network loop is U-similar to the modal loops at lam = 0 and 2."""
    ctrl = synth_unicycle.controller
    r = np.array([1.3, 0.4])
    cl = network_loop(unicycle, ctrl, [r, r])
    U = np.array([[1.0, 1.0], [1.0, -1.0]]) / np.sqrt(2)  # eigenvectors of P2: lam = 0, 2
    T = np.kron(U, np.eye(cl.A1.shape[0] // 2))
    for k, lam in enumerate((0.0, 2.0)):
        m = closed_loop(unicycle, ctrl.at(r), r, lam)
        d = m.d
        np.testing.assert_allclose((T.T @ cl.A1 @ T)[k * d:(k + 1) * d, k * d:(k + 1) * d], m.A1, atol=1e-9)
        np.testing.assert_allclose((T.T @ cl.A2 @ T)[k * d:(k + 1) * d, k * d:(k + 1) * d], m.A2, atol=1e-9)


@pytest.mark.slow
def test_centralised_analysis_brackets_the_mismatch_certificate(unicycle, synth_unicycle):
    """Agents 1, 2 on rho1^(1), rho1^(2) gridded independently with |rho1^(1) - rho1^(2)| <= 2 dbar
    (so rho_bar = their mean is in the box, rate-bounded, and |delta_i| <= dbar), rho2 common.
    The decomposed mismatch certificate's (P (x) I, Q (x) I, R (x) I) is feasible for this
    centralised LMI (P affine in all three parameters) at every grid point, hence
        frozen network H-inf peak <= centralised gamma <= decomposed gamma(dbar)."""
    ctrl = synth_unicycle.controller
    dbar = 1.0
    dec = analyze_controller(unicycle, ctrl, region="box", mismatch=[dbar, 0.0], controller_rho="own")
    assert dec.max_eig < 0 and dec.box_bound < 0
    axis = np.linspace(-5.0, 5.0, 6)  # spacing 2 = 2 dbar
    pts = np.array([(a, b, r2) for a in axis for b in axis for r2 in (0.0, 1.0) if abs(a - b) <= 2 * dbar + 1e-12])

    def system(r, lam):
        return network_loop(unicycle, ctrl, [np.array([r[0], r[2]]), np.array([r[1], r[2]])])

    v = unicycle.box.rate
    rv = np.array([(s1 * v[0], s2 * v[0], s3 * v[1]) for s1 in (-1, 1) for s2 in (-1, 1) for s3 in (-1, 1)])
    cen = analyze(system, pts, rv, (0.0,), unicycle.delay.tau_bar, np.array([0.0, 0.0, unicycle.delay.grad[1]]))
    assert cen.max_eig < 0
    peak = max(hinf_sweep(system(r, 0.0), float(unicycle.delay.tau([r[0], r[2]])))[0] for r in pts)
    assert peak <= cen.gamma * (1 + 1e-6)
    assert cen.gamma <= dec.gamma * (1 + 1e-3)
