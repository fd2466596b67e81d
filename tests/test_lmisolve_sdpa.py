"""SDPA given the LMIs as data (LMIProblem.solve_sdpa), the synthesis's path with the default solver:
closed forms, a second computation of the same problem through cvxpy, and its status words."""

import numpy as np
import pytest
from scipy import sparse

from lpvctrl.lmi.lmisolve import LMIProblem
from lpvctrl.lmi.solvers import Infeasible, available_solvers, solve

pytest.importorskip("sdpap")


def _vec_rows(*mats):
    """F with row k = vec(F_k) (each F_k symmetric m x m)."""
    return sparse.csr_matrix(np.stack([np.asarray(M, float).reshape(-1) for M in mats]))


def test_lambda_max_and_a_linear_row_in_closed_form():
    # min t s.t. M - t I <= 0 is lambda_max(M); with the row t >= c the answer is max(lambda_max, c)
    rng = np.random.default_rng(3)
    G = rng.normal(size=(5, 5))
    M = G + G.T
    lam = float(np.linalg.eigvalsh(M)[-1])
    lp = LMIProblem(1)
    lp.add_lmi(M, _vec_rows(-np.eye(5)))
    x, rep = lp.solve_sdpa(np.array([1.0]))
    # (SDPA often ends this one at pdFEAS: accepted, flagged inaccurate, as cvxpy words it)
    assert rep.solver == "SDPA" and rep.status in ("optimal", "optimal_inaccurate") and rep.history
    assert rep.inaccurate == (rep.status == "optimal_inaccurate")
    assert x[0] == pytest.approx(lam, rel=1e-6, abs=1e-7)
    lp.add_linear(np.array([1.0]), lam + 2.0)
    x2, _ = lp.solve_sdpa(np.array([1.0]))
    assert x2[0] == pytest.approx(lam + 2.0, rel=1e-6)


def test_two_variables_and_a_margin():
    # min x1 + x2 s.t. diag(1 - x1, 2 - x2) <= -0.5 I: x1 = 1.5, x2 = 2.5 (the margin moves both)
    lp = LMIProblem(2)
    lp.add_lmi(np.diag([1.0, 2.0]), _vec_rows(np.diag([-1.0, 0.0]), np.diag([0.0, -1.0])), margin=0.5)
    x, _ = lp.solve_sdpa(np.array([1.0, 1.0]))
    np.testing.assert_allclose(x, [1.5, 2.5], rtol=1e-6)
    assert lp.satisfied(x)


def test_infeasible_is_refused_as_infeasible():
    # I + x 0 <= 0 has no solution
    lp = LMIProblem(1)
    lp.add_lmi(np.eye(2), _vec_rows(np.zeros((2, 2))))
    with pytest.raises(Infeasible, match="SDPA"):
        lp.solve_sdpa(np.array([1.0]))


def test_the_synthesis_as_data_is_the_synthesis_through_cvxpy(toy):
    # one problem, solved twice: as data (the default path) and through cvxpy's SDPA interface
    from lpvctrl.lmi.synthesis import build_synthesis

    sp = build_synthesis(toy)
    a, a0 = sp.gamma_row
    x, rep = sp.direct().solve_sdpa(a)
    rep_cvx = solve(sp.problem, "SDPA")
    g_direct = sp.values(x)["gamma"]
    g_cvx = sp.values()["gamma"]
    assert g_direct == pytest.approx(g_cvx, rel=1e-6)
    assert rep.status == rep_cvx.status and len(rep.history) == len(rep_cvx.history)
    assert sp.direct().satisfied(x, rtol=1e-6)


def test_the_solver_list_needs_no_cvxpy_and_agrees_with_it():
    import cvxpy as cp

    from lpvctrl.lmi.solvers import SDP_SOLVER_MODULES

    assert set(available_solvers()) == {s for s in cp.installed_solvers() if s in SDP_SOLVER_MODULES}


def test_a_solve_cut_at_its_iteration_limit_is_no_solution(toy):
    # 5 iterations of the toy synthesis: SDPA stops short (noINFO or an inaccurate phase at the
    # limit), which is never returned as a solution (SolverFailed: Infeasible or Inaccurate)
    from lpvctrl.lmi.solvers import SolverFailed
    from lpvctrl.lmi.synthesis import build_synthesis

    sp = build_synthesis(toy)
    x, rep = sp.direct().solve_sdpa(sp.gamma_row[0])
    assert len(rep.history) > 5  # the full solve needs more than the limit below
    with pytest.raises(SolverFailed, match="SDPA"):
        sp.direct().solve_sdpa(sp.gamma_row[0], maxIteration=5)


def test_an_equality_row_binds():
    # the LP above with x2 = x1 + 2: x1 = 1.5, x2 = 3.5 (without the row: 1.5, 2.5)
    lp = LMIProblem(2)
    lp.add_lmi(np.diag([1.0, 2.0]), _vec_rows(np.diag([-1.0, 0.0]), np.diag([0.0, -1.0])), margin=0.5)
    lp.add_equality(np.array([1.0, -1.0]), 2.0)
    x, _ = lp.solve_sdpa(np.array([1.0, 1.0]))
    np.testing.assert_allclose(x, [1.5, 3.5], rtol=1e-6)
    assert lp.satisfied(x, rtol=1e-6)
    with pytest.raises(ValueError, match="equality"):  # Clarabel's direct path has no equality rows
        lp.solve(np.array([1.0, 1.0]))


@pytest.mark.parametrize("region", ["box", "grid"])
def test_an_analysis_as_data_is_the_analysis_through_cvxpy(synth_toy, toy, monkeypatch, region):
    # the toy controller's analysis LMI with SDPA, as data and through cvxpy: one gamma (the box
    # region has the curvature conditions, and with them equality rows where a diagonal is zero)
    from lpvctrl.lmi import analysis, witness

    ctrl = synth_toy.controller
    pts = None if region == "box" else toy.box.grid(3)
    with witness.disabled():
        direct = analysis.analyze_controller(toy, ctrl, pts, region=region, solver="SDPA", fallback=())
        monkeypatch.setattr(analysis, "DIRECT_SOLVERS", ())
        through = analysis.analyze_controller(toy, ctrl, pts, region=region, solver="SDPA", fallback=())
    assert direct.holds and through.holds
    assert direct.gamma == pytest.approx(through.gamma, rel=1e-5)
