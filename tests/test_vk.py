"""V-K iteration and its whole-box LMI (lpvctrl.synth.vk) against the analysis LMI of MATH §3.3."""

import dataclasses
import json

import numpy as np
import pytest

import lpvctrl
from lpvctrl.certify.dde import hinf_sweep, spectral_abscissa
from lpvctrl.lmi.analysis import theta_blocks
from lpvctrl.model.modal import closed_loop
from lpvctrl.model.controller import content_sha256
from lpvctrl.paper.published import published_controller
from lpvctrl.synth import vk


def _theta_worst(plant, ctrl, a, gamma, pts):
    worst = -np.inf
    for rho in pts:
        P = a.P[0] + sum(r * Pj for r, Pj in zip(rho, a.P[1:]))
        worst = max(worst, float(-np.linalg.eigvalsh(P)[0]))
        for rd in plant.box.rate_vertices():
            dP = sum(v * Pj for v, Pj in zip(rd, a.P[1:]))
            for lam in plant.lam_range:
                cl = closed_loop(plant, ctrl.at(rho), rho, lam)
                T = theta_blocks(cl, P, dP, a.Q, a.R, gamma, plant.delay.tau_bar, float(plant.delay.tau_dot(rd)))
                worst = max(worst, float(np.linalg.eigvalsh(T)[-1]))
    return worst


def test_lifted_form_on_the_closed_loop_subspace_is_theta(unicycle):
    """On ker H (eta = xi') the G term vanishes and W's quadratic form, z eliminated, is the
    Schur complement of Theta (MATH §3.3) in its (-gamma I, -R) blocks: checked for random P, Q, R,
    G, gamma on a real closed loop (so the two codes, written apart, encode the same bound)."""
    rng = np.random.default_rng(3)
    plant, ctrl = unicycle, published_controller("unicycle")
    d, nw, nz, s = 2 * plant.n, plant.nw, plant.nz, plant.s
    sym = lambda: (lambda M: M + M.T)(rng.standard_normal((d, d)))  # noqa: E731
    P, Q, R = [sym() for _ in range(s + 1)], sym(), sym() + 20 * np.eye(d)
    G = rng.standard_normal((3 * d + nw, d))
    gamma = 0.7
    rho, rd, lam = np.array([1.3, 0.4]), np.array([-5.0, 5.0]), 1.7
    W = vk.lifted_lmi(plant, rho, rd, lam, {k: list(v) for k, v in ctrl.gains.items()}, P, Q, R, G, gamma)
    cl = closed_loop(plant, ctrl.at(rho), rho, lam)
    K = np.vstack([np.hstack([cl.A1, cl.A2, cl.B]), np.eye(2 * d + nw)])  # nu = K zeta spans ker H
    m = 3 * d + nw
    Wz = W[:m, :m] - W[:m, m:] @ np.linalg.solve(W[m:, m:], W[m:, :m])
    lifted = K.T @ Wz @ K
    Pr = P[0] + sum(r * Pj for r, Pj in zip(rho, P[1:]))
    dP = sum(v * Pj for v, Pj in zip(rd, P[1:]))
    T = theta_blocks(cl, Pr, dP, Q, R, gamma, plant.delay.tau_bar, float(plant.delay.tau_dot(rd)))
    k = 2 * d + nw
    schur = T[:k, :k] - T[:k, k:] @ np.linalg.solve(T[k:, k:], T[k:, :k])
    np.testing.assert_allclose(lifted, schur, rtol=1e-9, atol=1e-9 * np.abs(schur).max())


@pytest.fixture(scope="module")
def vk_vtol(vtol):
    return vk.vk_iterate(vtol, published_controller("vtol"), max_iter=2)


@pytest.mark.slow
def test_whole_box_analysis_holds_between_the_vertices(vtol, vk_vtol):
    """The vertex LMIs' P, Q, R at the whole-box gamma satisfy Theta < 0 on a fine grid of the
    box (points the solve never saw), and the gamma bounds every frozen H-inf peak there."""
    a = vk_vtol.analysis
    ctrl = vk_vtol.controller
    assert a.max_eig < 0 and ctrl.gamma == a.gamma
    pts = vtol.box.grid(11)
    assert _theta_worst(vtol, ctrl, a, a.gamma, pts) < 0
    for rho in pts[::2]:
        for lam in np.linspace(*vtol.lam_range, 5):
            cl = closed_loop(vtol, ctrl.at(rho), rho, lam)
            tau = float(vtol.delay.tau(rho))
            assert spectral_abscissa(cl.A1, cl.A2, tau) < 0
            assert hinf_sweep(cl, tau)[0] <= a.gamma


@pytest.mark.slow
def test_vk_gamma_never_increases(vk_vtol):
    g = vk_vtol.gammas
    assert len(g) == 3 and all(b <= a * (1 + 1e-6) for a, b in zip(g, g[1:]))
    assert g[-1] < g[0] * 0.99  # the controller step does move gamma on this loop
    steps = vk_vtol.history
    assert [s.kind for s in steps] == ["analysis", "controller", "analysis", "controller", "analysis"]
    assert all(s.accepted and s.max_eig < 0 for s in steps if s.kind == "analysis")  # what certifies
    info = vk_vtol.controller.info["vk"]
    assert info["gammas"] == g and json.dumps(info)  # recorded, and JSON-able for the controller file


@pytest.mark.slow
def test_understated_gamma_is_rejected_by_the_recheck(vtol, vk_vtol):
    a = vk_vtol.analysis
    gains = {k: list(v) for k, v in vk_vtol.controller.gains.items()}
    assert vk._numeric_worst(vtol, gains, a.P, a.Q, a.R, a.G, a.gamma) < 0
    assert vk._numeric_worst(vtol, gains, a.P, a.Q, a.R, a.G, 0.9 * a.gamma) > 0


@pytest.mark.slow
def test_direct_solver_agrees_with_cvxpy(unicycle):
    ctrl = published_controller("unicycle")
    a = vk.analyze_whole_box(unicycle, ctrl, solver="direct")
    b = vk.analyze_whole_box(unicycle, ctrl, solver="CLARABEL")
    assert a.max_eig < 0 and b.max_eig < 0
    assert a.gamma == pytest.approx(b.gamma, rel=1e-5)


def test_cli_tighten_errors_and_figure(tmp_path, capsys):
    from lpvctrl.app.cli import main

    src = tmp_path / "c.json"
    published_controller("vtol").save(src)
    assert main(["tighten", str(src), "--out", str(tmp_path / "o.txt")]) == 2
    assert "expected a .json file name" in capsys.readouterr().err
    assert main(["tighten", str(src), "--out", str(tmp_path / "o.json"), "--rtol", "2"]) == 2
    assert "--rtol" in capsys.readouterr().err
    assert main(["vk-figure", str(src), "--out", str(tmp_path / "f.png")]) == 2
    assert "info.vk.gammas" in capsys.readouterr().err
    d = json.loads(src.read_text())
    d["info"]["vk"] = {"gammas": [3.9, 3.5, 3.4]}
    src.write_text(json.dumps(d))
    assert main(["vk-figure", str(src), "--out", str(tmp_path / "f.png")]) == 2  # an edited record (issue 22)
    assert "content_sha256" in capsys.readouterr().err
    d["content_sha256"] = content_sha256(d)
    src.write_text(json.dumps(d))
    assert main(["vk-figure", str(src), "--out", str(tmp_path / "f.png")]) == 0
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"
    assert not (tmp_path / "o.json").exists()


@pytest.mark.slow
def test_fast_certificate_proves_the_claim_and_rejects_an_understated_one(vtol, synth_vtol):
    """The solver-free part (synthesis LMI at the vertices, LKF transfer) proves the synthesis
    gamma on the whole box; the reduced whole-box analysis tightens it, and so does the lifted
    one, to the same value within solver accuracy (two computations); an understated gamma in
    the synthesis values makes the vertex re-check fail."""
    from lpvctrl.certify.fast import fast_certificate

    ctrl = synth_vtol.controller
    claim = float(ctrl.info["gamma_claimed"])
    c = fast_certificate(vtol, dataclasses.replace(ctrl, gamma=claim), synth_vtol.values)
    assert c.passed, c.summary()
    names = [k.name for k in c.checks]
    assert names == ["synthesis_lmi", "lkf_transfer", "analysis_box", "frozen_spectrum", "frozen_hinf"]
    peak = c.checks[-1].data["peak"]
    assert peak <= c.gamma_certified <= claim
    cl = fast_certificate(vtol, dataclasses.replace(ctrl, gamma=claim), synth_vtol.values, tight="lifted")
    assert cl.passed and [k.name for k in cl.checks][2] == "analysis_lifted"
    assert cl.gamma_certified == pytest.approx(c.gamma_certified, rel=0.01)
    with pytest.raises(ValueError, match="tight: expected"):
        fast_certificate(vtol, ctrl, synth_vtol.values, tight="grid")
    bad = dict(synth_vtol.values, gamma=0.9 * synth_vtol.values["gamma"])
    c2 = fast_certificate(vtol, dataclasses.replace(ctrl, gamma=claim), bad, tight=False)
    assert not c2.checks[0].passed


def test_direct_clarabel_lmi_known_answer():
    """minimise t subject to M - t I <= 0 and t >= -10: t = lambda_max(M); the svec of
    off-diagonal entries (sqrt 2 scaling, upper triangle by columns) must be right for this."""
    from scipy import sparse

    from lpvctrl.lmi.lmisolve import LMIProblem

    rng = np.random.default_rng(1)
    A = rng.standard_normal((5, 5))
    M = A + A.T
    lp = LMIProblem(1)
    lp.add_lmi(M, sparse.csr_matrix(-np.eye(5).reshape(1, -1)))
    lp.add_linear(np.array([1.0]), -10.0)
    x, rep = lp.solve(np.array([1.0]))
    assert rep.status == "Solved"
    assert x[0] == pytest.approx(np.linalg.eigvalsh(M)[-1], abs=1e-6)


def test_vk_figure_draws_one_line_per_controller_of_a_plant():
    """Two tightened controllers of one plant share its panel (a second file used to replace the
    first one silently); a second plant gets its own panel."""
    from lpvctrl.app.cli_tight import vk_figure

    fig = vk_figure({"unicycle": [("a", [0.13, 0.12]), ("b", [0.119, 0.116, 0.1158])], "vtol": [("c", [3.8, 3.4])]})
    assert len(fig.axes) == 2
    assert [len(ax.lines) for ax in fig.axes] == [2, 1]
    assert fig.axes[0].lines[1].get_ydata()[-1] == pytest.approx(0.1158)


def test_vk_figure_says_what_the_certificates_cover(synth_unicycle):
    """Each panel carries the coverage of its controllers' certificates (read from the file, which
    is untrusted: a missing or malformed coverage is said, not invented)."""
    from lpvctrl.app.cli_tight import _coverage_text, vk_figure

    info = dict(synth_unicycle.controller.info)
    text = _coverage_text(info)
    assert text.startswith("covers: box: rho1 in [-5, 5]") and "region: whole box" in text
    assert _coverage_text({}) == "coverage: not recorded in the file"
    assert _coverage_text({"coverage": {"params": ["a"]}}).startswith("coverage: unreadable in the file")
    fig = vk_figure({"unicycle": [("a", [0.13, 0.12])]}, {"unicycle": text})
    assert "region: whole box" in fig.axes[0].get_xlabel().replace("\n", " ")
