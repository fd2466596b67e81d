"""The augmented Wirtinger functional (analysis.theta_wirtinger, functional="wirtinger"), anchored
in known answers: published and closed-form delay margins, containment of the Jensen bound
(checked with numpy on a Jensen solution), the frozen H-inf peak as a floor."""

from __future__ import annotations

import numpy as np
import pytest

from lpvctrl.certify.dde import spectral_abscissa
from lpvctrl.lmi.analysis import analyze_controller, max_delay, theta_wirtinger

A_CLASSIC = np.array([[-2.0, 0.0], [0.0, -0.9]])
AD_CLASSIC = np.array([[-1.0, 0.0], [-1.0, -1.0]])


def _true_margin(A, Ad, lo, hi):
    """The first delay at which a characteristic root crosses into Re s >= 0 (bisection on the
    spectral abscissa, an independent computation from the LMIs)."""
    assert spectral_abscissa(A, Ad, lo, M=40) < 0 < spectral_abscissa(A, Ad, hi, M=40)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if spectral_abscissa(A, Ad, mid, M=40) < 0 else (lo, mid)
    return lo


def test_delay_margins_reproduce_the_published_values():
    """The classic example (A = diag(-2, -0.9), Ad = [[-1, 0], [-1, -1]]), Seuret & Gouaisbaut 2013,
    Table 1: Jensen's bound 4.47, the Wirtinger-based one 6.059, the true margin 6.1725 (here
    computed independently from the characteristic roots). The scalar x' = -x(t - tau) has the
    closed-form margin pi/2."""
    true = _true_margin(A_CLASSIC, AD_CLASSIC, 5.0, 7.0)
    assert true == pytest.approx(6.1725, abs=1e-3)
    jen = max_delay(A_CLASSIC, AD_CLASSIC, tol=1e-3)
    wir = max_delay(A_CLASSIC, AD_CLASSIC, tol=1e-3, functional="wirtinger")
    assert jen == pytest.approx(4.47, abs=0.01)
    assert wir == pytest.approx(6.059, abs=0.005)
    assert wir < true
    s_jen = max_delay([[0.0]], [[-1.0]], hi=3.0, tol=1e-3)
    s_wir = max_delay([[0.0]], [[-1.0]], hi=3.0, tol=1e-3, functional="wirtinger")
    assert s_jen < s_wir <= np.pi / 2
    assert s_wir > 0.99 * np.pi / 2  # within 1 % of the closed form


def _random_margins_sound(n_finite: int, n_independent: int):
    rng = np.random.default_rng(11)
    finite = independent = 0
    while finite < n_finite:
        n = int(rng.integers(1, 4))
        A = rng.standard_normal((n, n)) - 1.5 * np.eye(n)
        Ad = rng.standard_normal((n, n))
        if np.max(np.linalg.eigvals(A + Ad).real) >= -0.05:
            continue
        hi = 8.0
        unstable_at_hi = spectral_abscissa(A, Ad, hi, M=40) >= 0
        if not unstable_at_hi and independent >= n_independent:
            continue
        finite += unstable_at_hi
        independent += not unstable_at_hi
        jen = max_delay(A, Ad, hi=hi, tol=2e-3)
        wir = max_delay(A, Ad, hi=hi, tol=2e-3, functional="wirtinger")
        assert wir >= jen - 2e-3
        if unstable_at_hi:
            scan = np.linspace(1e-3, hi, 200)
            k = next(i for i, t in enumerate(scan) if spectral_abscissa(A, Ad, t, M=40) >= 0)
            assert k > 0
            assert wir < _true_margin(A, Ad, scan[k - 1], scan[k])


def test_wirtinger_delay_margins_are_sound_and_no_worse_than_jensen():
    """Random stable delay systems of order 1-3: Jensen <= Wirtinger <= the true margin from the
    characteristic roots (a delay-independent system reaches the bisection's upper end). A
    stability test normalises P >= I; the Wirtinger functional's extra blocks must not be
    normalised with it, or it loses to Jensen on large delays (which it did). The first two of
    the sweep's systems (one with a finite margin, one delay-independent); the whole sweep is slow."""
    _random_margins_sound(1, 1)


@pytest.mark.slow
def test_wirtinger_delay_margins_sweep():
    """The same on the whole sweep: three systems with a finite margin, two delay-independent (154 s)."""
    _random_margins_sound(3, 2)


def test_wirtinger_lmi_contains_the_jensen_one(unicycle, synth_unicycle):
    """A Jensen (Theta_het) solution on the whole box, with the extra LKF blocks near zero, S = 0
    and Q2 near zero, satisfies the Wirtinger LMI at every vertex, rate vertex, lam end and delay:
    the containment the docstring argues, checked with numpy (a sign or block error fails it)."""
    from lpvctrl.model.modal import closed_loop

    ctrl = synth_unicycle.controller
    # the problem of tests/test_analysis_options.py::test_reduced_form_is_theta_het[box] (the same
    # options, so the session's witness store answers it when that test ran first: re-checked)
    r = analyze_controller(unicycle, ctrl, region="box", form="schur", solver="SDPA", fallback=())
    assert r.holds
    d = r.R.shape[0]
    small = 1e-9 * np.eye(d)
    Pa = {"P12": np.zeros((d, d)), "P13": np.zeros((d, d)), "P23": np.zeros((d, d)), "P22": small, "P33": small}
    worst = -np.inf
    tb = unicycle.delay.tau_bar
    for rho in unicycle.box.vertices():
        P = r.P[0] + sum(x * Pj for x, Pj in zip(rho, r.P[1:]))
        for rd in unicycle.box.rate_vertices():
            dP = sum(x * Pj for x, Pj in zip(rd, r.P[1:]))
            for lam in dict.fromkeys(unicycle.lam_range):
                cl = closed_loop(unicycle, ctrl.at(rho), rho, lam)
                for tau in (0.0, float(unicycle.delay.tau(rho)), tb):
                    M = theta_wirtinger(cl, P, dP, r.Q, small, r.R, Pa, np.zeros((2 * d, 2 * d)), r.gamma, tau, tb,
                                        float(unicycle.delay.tau_dot(rd)))
                    worst = max(worst, float(np.linalg.eigvalsh(M)[-1]))
    assert worst < 0


def _wirtinger_tighter_and_above_the_frozen_peak(plant, ctrl):
    from lpvctrl.certify.certificate import frozen_checks
    from lpvctrl.lmi.analysis import certificate_points

    # the certificate's own solvers (Clarabel, SDPA as the fallback): the Jensen problem is the
    # synthesis certificate's and the Wirtinger one `lpvctrl certify --functional wirtinger`'s, so
    # each is solved once in a session (lpvctrl/lmi/witness.py)
    jen = analyze_controller(plant, ctrl, region="box")
    wir = analyze_controller(plant, ctrl, region="box", functional="wirtinger")
    assert wir.holds and wir.functional == "wirtinger"
    assert wir.fine_max_eig < 0 and wir.box_bound < 0
    _, hinf = frozen_checks(plant, ctrl, certificate_points(plant.box, 2, 4))
    assert hinf.data["peak"] <= wir.gamma <= jen.gamma * (1 + 1e-3)
    assert wir.gamma < 0.99 * jen.gamma


def test_wirtinger_certificate_is_tighter_and_above_the_frozen_peak_small_plant(toy_delay, synth_toy_delay):
    """On the whole box the Wirtinger gamma of a synthesised controller is at most the Jensen one
    and at least the frozen H-inf peak; every numpy re-check holds (vertex LMIs, box bound, the
    fine grid between the vertices). On the long-delay one-state plant of tests/data (Jensen 1.305,
    Wirtinger 1.271, frozen peak 1.0; a second in all); the unicycle's version (17 s) is slow."""
    _wirtinger_tighter_and_above_the_frozen_peak(toy_delay, synth_toy_delay.controller)


@pytest.mark.slow
def test_wirtinger_certificate_is_tighter_and_above_the_frozen_peak(unicycle, synth_unicycle):
    """The same on the synthesised unicycle controller."""
    _wirtinger_tighter_and_above_the_frozen_peak(unicycle, synth_unicycle.controller)


def test_wirtinger_refuses_what_it_does_not_cover(unicycle, synth_unicycle):
    ctrl = synth_unicycle.controller
    with pytest.raises(ValueError, match="functional='wirtinger': needs delay_rate 'grad'"):
        analyze_controller(unicycle, ctrl, region="box", delay_rate="any", functional="wirtinger")
    with pytest.raises(ValueError, match="functional='wirtinger': mismatch channels are not supported"):
        analyze_controller(unicycle, ctrl, region="box", mismatch=[0.1, 0.0], functional="wirtinger")
    with pytest.raises(ValueError, match="functional: expected 'jensen' or 'wirtinger', got 'seuret'"):
        analyze_controller(unicycle, ctrl, region="box", functional="seuret")


def test_cli_delay_margin_with_the_wirtinger_functional(capsys):
    from lpvctrl.app.cli import main

    assert main(["delay-margin", "--A", "[[0.0]]", "--Ad", "[[-1.0]]", "--hi", "3", "--functional", "wirtinger"]) == 0
    out = capsys.readouterr().out
    assert "wirtinger functional" in out
    tau = float(out.strip().split("tau = ")[-1])
    assert 0.99 * np.pi / 2 < tau <= np.pi / 2
    with pytest.raises(SystemExit):
        main(["delay-margin", "--A", "[[0.0]]", "--Ad", "[[-1.0]]", "--functional", "nope"])


def test_cli_certify_with_the_wirtinger_functional(tmp_path, capsys, synth_toy_delay, toy_delay):
    """`lpvctrl certify FILE --functional wirtinger`: the headline whole-box check says which
    functional it used and certifies no more than the Jensen guarantee the file carries; options
    it does not cover are refused before any solve. On the long-delay plant of tests/data, whose
    Wirtinger certificate is tighter (above)."""
    from lpvctrl.app.cli import main

    f = tmp_path / "u.json"
    synth_toy_delay.controller.with_plant(toy_delay).save(f)
    assert main(["certify", str(f), "--functional", "wirtinger"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if "analysis_box" in ln)
    assert "wirtinger functional" in line and "[ok]" in line
    g = float(line.split("gamma ")[1].split()[0])
    assert g <= synth_toy_delay.controller.gamma * (1 + 1e-3)
    assert main(["certify", str(f), "--functional", "wirtinger", "--mismatch", "0.1"]) == 2
    assert "--functional wirtinger: needs --delay-rate grad and no --mismatch" in capsys.readouterr().err


def _random_wirtinger_lkf(rng, d, s):
    sym = lambda: (lambda M: M + M.T)(rng.standard_normal((d, d)))  # noqa: E731
    P = [sym() for _ in range(s + 1)]
    W = {"Q2": sym(), "P12": rng.standard_normal((d, d)), "P13": rng.standard_normal((d, d)),
         "P23": rng.standard_normal((d, d)), "P22": sym(), "P33": sym(), "S": rng.standard_normal((2 * d, 2 * d))}
    return P, sym(), sym(), W


def test_lifted_wirtinger_lmi_is_theta_wirtinger_on_the_closed_loop_subspace(unicycle, synth_unicycle):
    """Two implementations of one bound: on nu = [A_eta eta; eta] (the closed-loop equation holds,
    so the Finsler term G H vanishes for any G), the lifted LMI equals theta_wirtinger with its
    s block eliminated (+ h^2 A_eta^T R A_eta), for random LKF values at a vertex and an inner point."""
    from lpvctrl.lmi.lifted import _gains_lists, lifted_wirtinger_lmi
    from lpvctrl.model.modal import closed_loop

    rng = np.random.default_rng(5)
    ctrl = synth_unicycle.controller
    d, nw, nz, s = 2 * unicycle.n, unicycle.nw, unicycle.nz, unicycle.s
    P, Q, R, W = _random_wirtinger_lkf(rng, d, s)
    G = rng.standard_normal((6 * d + nw, d))
    tb = unicycle.delay.tau_bar
    for rho, rd, lam in ((unicycle.box.vertices()[1], unicycle.box.rate_vertices()[2], 2.0),
                         (np.array([1.3, 0.4]), np.array([-2.0, 3.0]), 0.7)):
        L = lifted_wirtinger_lmi(unicycle, rho, rd, lam, _gains_lists(ctrl), P, Q, R, W, G, 0.37)
        cl = closed_loop(unicycle, ctrl.at(rho), rho, lam)
        N = 5 * d + nw
        eye = np.eye(N)
        A_eta = cl.A1 @ eye[:d] + cl.A2 @ eye[d:2 * d] + cl.B @ eye[5 * d:]
        T = np.zeros((6 * d + nw + nz, N + nz))
        T[:d, :N] = A_eta
        T[d:6 * d + nw, :N] = np.eye(N)
        T[6 * d + nw:, N:] = np.eye(nz)
        Pr = P[0] + sum(r * Pj for r, Pj in zip(rho, P[1:]))
        dP = sum(r * Pj for r, Pj in zip(rd, P[1:]))
        Th = theta_wirtinger(cl, Pr, dP, Q, W["Q2"], R, W, W["S"], 0.37, float(unicycle.delay.tau(rho)), tb,
                             float(unicycle.delay.tau_dot(rd)))
        want = Th[:N + nz, :N + nz].copy()
        want[:N, :N] += tb ** 2 * A_eta.T @ R @ A_eta
        np.testing.assert_allclose(T.T @ L @ T, want, rtol=1e-10, atol=1e-9 * np.abs(want).max())


@pytest.mark.slow
def test_lifted_wirtinger_analysis_is_tighter_than_lifted_jensen(unicycle, synth_unicycle):
    """The lifted whole-box analysis of the synthesised unicycle controller: the Wirtinger gamma is
    at most the Jensen one (it contains it) and at least the frozen H-inf peak, with every vertex
    LMI re-checked by numpy."""
    from lpvctrl.certify.certificate import frozen_checks
    from lpvctrl.lmi.analysis import certificate_points
    from lpvctrl.lmi.lifted import analyze_whole_box

    ctrl = synth_unicycle.controller
    jen = analyze_whole_box(unicycle, ctrl)
    wir = analyze_whole_box(unicycle, ctrl, functional="wirtinger")
    assert jen.max_eig < 0 and wir.max_eig < 0 and wir.functional == "wirtinger" and set(wir.W) >= {"S", "Q2"}
    _, hinf = frozen_checks(unicycle, ctrl, certificate_points(unicycle.box, 2, 4))
    assert hinf.data["peak"] <= wir.gamma <= jen.gamma * (1 + 1e-3)
    assert wir.gamma < 0.97 * jen.gamma
    with pytest.raises(ValueError, match="functional: expected 'jensen' or 'wirtinger'"):
        analyze_whole_box(unicycle, ctrl, functional="free")


def _vk_wirtinger_never_raises_gamma(plant, synth):
    from lpvctrl.certify.certificate import frozen_checks
    from lpvctrl.lmi.analysis import certificate_points
    from lpvctrl.synth.vk import vk_iterate

    r = vk_iterate(plant, synth.controller, functional="wirtinger", max_iter=1, solver="SDPA")
    assert r.analysis.functional == "wirtinger" and r.analysis.max_eig < 0
    assert all(b <= a * (1 + 1e-9) for a, b in zip(r.gammas, r.gammas[1:]))
    assert r.controller.info["vk"]["functional"] == "wirtinger"
    _, hinf = frozen_checks(plant, r.controller, certificate_points(plant.box, 2, 4))
    assert hinf.data["peak"] <= r.controller.gamma


def test_vk_with_the_wirtinger_functional_never_raises_gamma_small_plant(toy, synth_toy):
    """One V-K round on the lifted Wirtinger LMI (SDPA) for the one-state plant of tests/data:
    gamma per round never rises, the final analysis is re-checked by numpy at every vertex, and the
    result stays above the frozen peak of the controller it certifies (3 s; the unicycle's version,
    67 s, is under slow)."""
    _vk_wirtinger_never_raises_gamma(toy, synth_toy)


@pytest.mark.slow
def test_vk_with_the_wirtinger_functional_never_raises_gamma(unicycle, synth_unicycle):
    """The same on the unicycle (67 s)."""
    _vk_wirtinger_never_raises_gamma(unicycle, synth_unicycle)


def test_wirtinger_refuses_a_bound_on_the_delay_rate(unicycle, synth_unicycle):
    """A bound |tau_dot| <= d covers Theta_het at tau_dot = d (it is increasing in tau_dot), not
    the Wirtinger LMI, which is affine but not monotone in tau_dot: refused, not imposed at d only."""
    with pytest.raises(ValueError, match="functional='wirtinger': needs delay_rate 'grad'.*got 0.3"):
        analyze_controller(unicycle, synth_unicycle.controller, region="box", delay_rate=0.3, functional="wirtinger")
    with pytest.raises(ValueError, match="functional='wirtinger': needs delay_rate 'grad'"):
        max_delay([[0.0]], [[-1.0]], delay_rate=0.5, functional="wirtinger")
