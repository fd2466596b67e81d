"""Corrected synthesis (MATH §4.3-§4.4) on both examples, with its certificate."""

import numpy as np
import pytest

import lpvctrl
from lpvctrl.lmi.synthesis import build_synthesis
from lpvctrl.model.modal import closed_loop
from lpvctrl.synth import synthesize


@pytest.mark.parametrize("fixture,gamma_ref", [("synth_unicycle", 0.303), ("synth_vtol", 3.72)])
def test_gamma_star_matches_reference(request, fixture, gamma_ref):
    """MATH §5.6: gamma_synth about 0.303 (unicycle) and 3.72 (VTOL), within 2 %."""
    res = request.getfixturevalue(fixture)
    assert res.gamma_star == pytest.approx(gamma_ref, rel=0.02)
    # the conditioning pass keeps the synthesis's gamma within its 5 % slack
    claimed = res.controller.info["gamma_claimed"]
    assert res.gamma_star <= claimed <= 1.05 * res.gamma_star * (1 + 1e-6)
    # the guarantee is the whole-box analysis certificate, at most the synthesis's own bound
    assert res.controller.gamma == res.certificate.gamma_certified <= claimed


@pytest.mark.parametrize("fixture", ["synth_unicycle", "synth_vtol"])
def test_certificate_passes_and_is_independent(request, fixture):
    res = request.getfixturevalue(fixture)
    cert = res.certificate
    assert cert.passed, cert.summary()
    names = {c.name for c in cert.checks}
    assert names == {"analysis_box", "analysis", "synthesis_lmi", "lkf_transfer", "frozen_spectrum", "frozen_hinf"}
    assert cert.gamma_certified <= res.controller.info["gamma_claimed"]
    ana = next(c for c in cert.checks if c.name == "analysis")
    assert ana.data["points"] >= 5 ** res.controller.s  # at least 4x finer than the 2-point vertex grid


def test_certificate_fails_an_understated_gamma(synth_vtol, vtol):
    """A controller that claims half its gamma is caught by the analysis, the LKF transfer and the
    frozen H-inf checks: the certificate can fail."""
    import dataclasses

    from lpvctrl.certify.certificate import certify

    res = synth_vtol
    half = 0.5 * res.controller.info["gamma_claimed"]
    liar = dataclasses.replace(res.controller, gamma=half, info=dict(res.controller.info, gamma_claimed=half))
    cert = certify(vtol, liar, values=res.values, synthesis_points=vtol.box.vertices())
    failed = {c.name for c in cert.checks if not c.passed}
    assert not cert.passed and {"analysis_box", "analysis", "lkf_transfer", "frozen_hinf"} <= failed
    assert "synthesis_lmi" not in failed  # the LMI values themselves are untouched


@pytest.mark.parametrize("fixture", ["synth_unicycle", "synth_vtol"])
def test_recovery_reproduces_transformed_blocks(request, fixture):
    """Z^T V A1cl Z equals the synthesis block A1 built from the variables (MATH §4.2), at a
    point that is not a vertex: an independent check of the recovery algebra."""
    res = request.getfixturevalue(fixture)
    plant = lpvctrl.load_plant(res.controller.plant_name)
    v = res.values
    X, Y = v["X"], v["Y"]
    from lpvctrl.lmi.recover import factor_NM

    N, MT = factor_NM(X, Y, res.controller.info["factorization"])
    n = plant.n
    Z = np.block([[Y, np.eye(n)], [MT, np.zeros((n, n))]])
    ZtV = np.block([[np.eye(n), np.zeros((n, n))], [X, N]])
    rho = 0.37 * plant.box.lower + 0.63 * plant.box.upper
    for lam in (0.0, 1.3, 2.0):
        cl = closed_loop(plant, res.controller.at(rho), rho, lam)
        A = plant.part("A_a1", rho)
        B2, Cy = plant.part("B_a2", rho), plant.part("C_a21", rho)
        Aa = v["Aa"][0] + sum(r * a for r, a in zip(rho, v["Aa"][1:]))
        Bh = v["Bh"][0] + sum(r * b for r, b in zip(rho, v["Bh"][1:]))
        A1 = np.block([[A @ Y + B2 @ v["Cah"], A + B2 @ v["Dh"] @ Cy], [Aa, X @ A + Bh @ Cy]])
        np.testing.assert_allclose(ZtV @ cl.A1 @ Z, A1, atol=1e-7 * max(1, np.abs(A1).max()))


@pytest.mark.parametrize("fixture", ["synth_unicycle", "synth_vtol"])
def test_frozen_hinf_fine_sweep_below_gamma(request, fixture):
    """A second computation: the frozen H-inf norm (dense frequency sweep of the delay transfer
    matrix, every lam in a fine grid, tau at its extremes) never exceeds the certified gamma."""
    from lpvctrl.certify.dde import hinf_sweep, spectral_abscissa

    res = request.getfixturevalue(fixture)
    plant = lpvctrl.load_plant(res.controller.plant_name)
    gamma = res.certificate.gamma_certified
    w = np.concatenate([[0.0], np.logspace(-4, 4, 3000)])
    for rho in plant.box.grid(3):
        for lam in np.linspace(0, 2, 7):
            cl = closed_loop(plant, res.controller.at(rho), rho, lam)
            for tau in (0.0, float(plant.delay.tau(rho)), plant.delay.tau_bar):
                assert spectral_abscissa(cl.A1, cl.A2, tau) < 0
                assert hinf_sweep(cl, tau, w)[0] <= gamma * (1 + 1e-6)


def test_gains_have_the_published_structure(synth_vtol):
    """Ma, Mb, Ba affine in rho; Ca, Cb, Da constant (as the published gains, MATH §4.5 F1)."""
    g = synth_vtol.controller.gains
    for k in ("Ca", "Cb", "Da"):
        assert not np.any(g[k][1:])
    assert np.any(g["Ma"][1:])


def test_vertex_mode_rejects_rho_dependent_measurement(tmp_path):
    import tomllib

    from lpvctrl.model.plantfile import example_path, plant_from_dict

    d = tomllib.loads(example_path("unicycle").read_text())
    d["matrices"]["C_a21"]["rho1"] = [[0.1, 0.0], [0.0, 0.0]]
    p = plant_from_dict(d)
    with pytest.raises(lpvctrl.AssumptionError, match=r"matrices\.C_a21: vertex mode needs it constant"):
        build_synthesis(p)


def test_infeasible_plant_raises_with_status():
    """An unstabilisable plant: no input authority (B2 = 0) on an unstable state."""
    import tomllib

    from lpvctrl.model.plantfile import example_path, plant_from_dict
    from lpvctrl.lmi.solvers import Infeasible

    d = tomllib.loads(example_path("unicycle").read_text())
    d["matrices"]["B_a2"]["const"] = [[0.0, 0.0], [0.0, 0.0]]
    d["matrices"]["A_a1"]["const"] = [[1.0, 0.0], [0.0, 1.0]]
    p = plant_from_dict(d)
    with pytest.raises(Infeasible, match=r"(infeasible|failed)"):
        synthesize(p, certify_result=False, condition=False)


@pytest.mark.slow
def test_grid_mode_vtol_agrees_with_vertex(synth_vtol, vtol):
    """The paper's 50-point grid gives the same gamma as the exact vertex form (MATH §5.4)."""
    res = synthesize(vtol, mode="grid", grid=50)
    assert res.gamma_star == pytest.approx(synth_vtol.gamma_star, rel=0.01)
    assert res.certificate.passed


def test_decomposition_against_the_centralised_problem(vtol, synth_vtol):
    """Theorem 2.1 checked against a second computation. For N = 2 (P = [[1, -1], [-1, 1]],
    eigenvalues exactly {0, 2}) the centralised problem on the whole network lies between the
    single-mode problems and the distributed one:
        max(gamma_mode(0), gamma_mode(2)) <= gamma_central <= gamma_distributed,
    because the distributed solution is a centralised one (I (x) variables), and every principal
    modal block of a feasible centralised LMI is a feasible modal LMI (U-congruence)."""
    import dataclasses

    from lpvctrl.synth.central import centralised_gamma
    from lpvctrl.lmi.synthesis import build_synthesis
    from lpvctrl.lmi.solvers import solve

    g_central, _, _ = centralised_gamma(vtol, np.array([[[1.0, -1.0], [-1.0, 1.0]]]))
    g_modes = []
    for lam in (0.0, 2.0):
        sp = build_synthesis(dataclasses.replace(vtol, lam_range=(lam, lam),
                                                 patterns=lpvctrl.PatternFamily(np.full((1, 1, 1), lam))))
        solve(sp.problem)
        g_modes.append(sp.values()["gamma"])
    tol = 1e-4  # relative accuracy of the interior-point solves
    assert max(g_modes) <= g_central * (1 + tol)
    assert g_central <= synth_vtol.gamma_star * (1 + tol)
