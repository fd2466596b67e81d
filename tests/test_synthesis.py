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
    assert names == {"analysis_box", "analysis", "cross_check", "synthesis_lmi", "lkf_transfer", "frozen_spectrum",
                     "frozen_hinf"}  # cross_check: the grid value not above the box value (issue 22 item 16)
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


def test_infeasible_plant_raises_with_status(monkeypatch):
    """An unstabilisable plant: no input authority (B2 = 0) on an unstable state. The diagnosis
    refuses it before any solver; with the diagnosis switched off, the solver's infeasibility
    names the same likely cause."""
    import tomllib

    from lpvctrl.model.plantfile import example_path, plant_from_dict
    from lpvctrl.lmi.solvers import Infeasible

    d = tomllib.loads(example_path("unicycle").read_text())
    d["matrices"]["B_a2"]["const"] = [[0.0, 0.0], [0.0, 0.0]]
    d["matrices"]["A_a1"]["const"] = [[1.0, 0.0], [0.0, 1.0]]
    p = plant_from_dict(d)
    import lpvctrl.model.diagnose as diagnose

    with pytest.raises(diagnose.PlantDiagnosis, match=r"\(A, B2\) is not stabilisable at rho1 = .*no input reaches it"):
        synthesize(p, certify_result=False, condition=False)
    monkeypatch.setattr(diagnose, "check_plant", lambda plant: None)
    with pytest.raises(Infeasible, match=r"(infeasible|failed).*closest to failing: \(A, B2\) is not stabilisable"):
        synthesize(p, certify_result=False, condition=False)


@pytest.mark.slow
def test_grid_mode_vtol_agrees_with_vertex(synth_vtol, vtol):
    """The paper's 50-point grid gives the same gamma as the exact vertex form (MATH §5.4)."""
    res = synthesize(vtol, mode="grid", grid=50)
    assert res.gamma_star == pytest.approx(synth_vtol.gamma_star, rel=0.01)
    assert res.certificate.passed


@pytest.mark.slow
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


@pytest.fixture(scope="module")
def synth_unicycle_mismatch(unicycle):
    """The unicycle designed for a common-controller mismatch |rho1_i - rho1_bar| <= 1.5, at the
    S-procedure scalar the line search finds (eps = 4.49, gamma* = 0.792; the search itself is
    run by bench/bench_certificate.py)."""
    return synthesize(unicycle, mismatch=[1.5, 0.0], controller_rho="common", mismatch_eps=4.5)


@pytest.mark.slow
def test_mismatch_synthesis_certified_and_lkf_maps_back(unicycle, synth_unicycle_mismatch):
    """MATH §9.3 in the synthesis: the certificate (whole box, with the mismatch) passes, and, a
    solver-free check of the derivation, the synthesis's own LKF mapped back through Z with the
    multiplier D = eps I (common mode) satisfies Theta_het of the analysis at the synthesis's
    gamma on a fine grid."""
    from lpvctrl.lmi.analysis import _factor_channel, mismatch_channels, theta_blocks
    from lpvctrl.lmi.recover import factor_NM

    res = synth_unicycle_mismatch
    ctrl, v = res.controller, res.values
    cert = res.certificate
    assert cert.passed, cert.summary()
    assert cert.coverage.mismatch == (1.5, 0.0) and cert.coverage.controller_rho == "common"
    eps_s = ctrl.info["mismatch_eps"]
    n = unicycle.n
    _, MT = factor_NM(v["X"], v["Y"], ctrl.info["factorization"])
    Z = np.block([[v["Y"], np.eye(n)], [MT, np.zeros((n, n))]])
    Zi = np.linalg.inv(Z)
    P = [Zi.T @ M @ Zi for M in v["Pt"]]
    Q, R = Zi.T @ v["Qt"] @ Zi, Zi.T @ v["Rt"] @ Zi
    ch = mismatch_channels(unicycle, ctrl, [1.5, 0.0], "common")[0]
    cl0 = closed_loop(unicycle, ctrl.at(unicycle.box.lower), unicycle.box.lower, 0.0)
    Lx, Lz, Rs, r = _factor_channel(ch, cl0.d, cl0.C1.shape[0], cl0.B.shape[1])
    # the analysis factor L = [W; 0] with W orthogonal: D = W^T (eps I) W = eps I
    np.testing.assert_allclose(Lx[:n].T @ Lx[:n], np.eye(r), atol=1e-10)
    worst = -np.inf
    for rho in unicycle.box.grid(5):
        Pr = P[0] + sum(q * Pj for q, Pj in zip(rho, P[1:]))
        for rd in unicycle.box.rate_vertices():
            dP = sum(q * Pj for q, Pj in zip(rd, P[1:]))
            for lam in (0.0, 2.0):
                cl = closed_loop(unicycle, ctrl.at(rho), rho, lam)
                T = theta_blocks(cl, Pr, dP, Q, R, ctrl.info["gamma_claimed"], unicycle.delay.tau_bar,
                                 float(unicycle.delay.tau_dot(rd)), [(Lx, Lz, Rs[lam], 1.5, eps_s * np.eye(r))])
                worst = max(worst, float(np.linalg.eigvalsh(0.5 * (T + T.T))[-1]))
    assert worst < 0
