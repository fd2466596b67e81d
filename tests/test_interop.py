"""python-control interop: frozen controllers and Pade-approximated modal loops (optional extra)."""

import importlib.util

import numpy as np
import pytest

import lpvctrl
from lpvctrl.certify.dde import hinf_sweep, spectral_abscissa
from lpvctrl.model.modal import closed_loop
from lpvctrl.paper.published import published_controller

# found, not imported: collection (in each xdist worker) does not pay python-control's import (~2 s)
pytestmark = pytest.mark.skipif(importlib.util.find_spec("control") is None, reason="needs python-control (the control extra)")


def _frozen_loops(name):
    """The published controller's frozen modal loops at the box vertices, lam at both ends."""
    plant = lpvctrl.load_plant(name)
    ctrl = published_controller(name)
    for rho in plant.box.vertices():
        for lam in plant.lam_range:
            yield plant, ctrl, rho, lam, closed_loop(plant, ctrl.at(rho), rho, lam), float(plant.delay.tau(rho))


@pytest.mark.parametrize("name", ["unicycle", "vtol"])
def test_pade_loop_linfnorm_matches_the_sweep(name):
    """control.linfnorm (SLICOT ab13dd, a Hamiltonian bisection) of the Pade loop and the refined
    frequency sweep of the exact delay loop are two independent computations of one number."""
    pytest.importorskip("slycot")
    import control

    n, taus = 0, []
    for plant, ctrl, rho, lam, cl, tau in _frozen_loops(name):
        assert spectral_abscissa(cl.A1, cl.A2, tau) < 0
        sys = cl.to_control(tau, pade_order=6)
        assert np.all(np.real(sys.poles()) < 0)
        peak, _ = hinf_sweep(cl, tau)
        gpeak, _ = control.linfnorm(sys)
        assert gpeak == pytest.approx(peak, rel=0.01), (rho, lam, tau)
        n += 1
        taus.append(tau)
    assert max(taus) > 0
    assert n == 2 * len(lpvctrl.load_plant(name).box.vertices())


def test_pade_loop_names_and_delay_free_limit(unicycle):
    plant, ctrl, rho, lam, cl, tau = max(_frozen_loops("unicycle"), key=lambda t: t[-1])
    assert tau > 0
    sys = cl.to_control(tau, pade_order=4)
    assert sys.ninputs == plant.nw and sys.noutputs == plant.nz and sys.nstates == cl.d * 5
    assert sys.input_labels[0] == "w[0]" and sys.output_labels[-1] == f"z[{plant.nz - 1}]"
    assert sys.state_labels[0] == "xi[0]" and sys.state_labels[-1] == f"pade[{4 * cl.d - 1}]"
    # the Pade loop's response approaches the delay loop's at low frequency; tau = 0 is exact
    w = 0.3
    e = np.exp(-1j * w * tau)
    G = (cl.C1 + cl.C2 * e) @ np.linalg.solve(1j * w * np.eye(cl.d) - cl.A1 - cl.A2 * e, cl.B) + cl.D
    np.testing.assert_allclose(sys(1j * w), G, rtol=1e-6, atol=1e-9)
    sys0 = cl.to_control(0.0)
    assert sys0.nstates == cl.d
    np.testing.assert_allclose(sys0.A, cl.A1 + cl.A2)
    with pytest.raises(ValueError, match="pade_order"):
        cl.to_control(tau, pade_order=0)
    with pytest.raises(ValueError, match="tau"):
        cl.to_control(-1.0)


@pytest.mark.parametrize("name", ["unicycle", "vtol"])
def test_frozen_controller_closes_the_modal_loop(name):
    """Interconnecting Controller.to_control with the modal plant (nbr = lam xk, delay-free) by
    hand reproduces the project's closed_loop at tau = 0: an independent route to the same loop."""
    plant = lpvctrl.load_plant(name)
    ctrl = published_controller(name)
    rho = 0.5 * (plant.box.lower + plant.box.upper)
    lam = 1.3
    K = ctrl.to_control(rho)
    n, ny = plant.n, plant.ny
    assert K.input_labels == [f"y[{i}]" for i in range(ny)] + [f"nbr[{i}]" for i in range(n)]
    assert K.output_labels == [f"u[{i}]" for i in range(plant.nu)] and K.nstates == n
    md = plant.modal(rho, lam)
    Ak, Bk, Ck, Dk = K.A, K.B, K.C, K.D
    By, Bn, Dy, Dn = Bk[:, :ny], Bk[:, ny:], Dk[:, :ny], Dk[:, ny:]
    Ak_l, Ck_l = Ak + lam * Bn, Ck + lam * Dn  # nbr = lam xk at tau = 0 (the mode's delayed own state)
    C2 = md["C21"] + md["C22"]
    A = np.block([[md["A1"] + md["A2"] + md["B2"] @ Dy @ C2, md["B2"] @ Ck_l], [By @ C2, Ak_l]])
    cl = closed_loop(plant, ctrl.at(rho), rho, lam)
    np.testing.assert_allclose(A, cl.A1 + cl.A2, rtol=1e-12, atol=1e-12)
