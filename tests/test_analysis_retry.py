"""The two retries of :func:`lpvctrl.lmi.analysis.analyze` (issue 18: loops, not recursion): the
reduced form falling back to Theta_het, with its failure marker in the witness store, and the
region="box" retry with a ten times larger margin. Each on a one-state problem (a few small solves)."""

import numpy as np
import pytest

from lpvctrl.lmi import analysis, witness
from lpvctrl.lmi.analysis import analyze
from lpvctrl.lmi.solvers import Infeasible
from lpvctrl.model.modal import open_loop_delay_system


def _first_order(**kw):
    """x' = -2 x - 0.1 x(t - tau) + w, z = x, tau <= 0.5 (gamma a little under 1/2)."""
    cl = open_loop_delay_system([[-2.0]], [[-0.1]], B=[[1.0]], C=[[1.0]])
    return analyze(lambda rho, lam: cl, np.zeros((1, 0)), np.zeros((1, 0)), (0.0,), 0.5, **kw)


def _rotation(rho, lam):
    """Frozen-parameter rotation x' = [[-0.1, rho], [-rho, -0.1]] x + [1, 0]' w, z = x_1: gamma 10 on [-1, 1]."""
    A = np.array([[-0.1, rho[0]], [-rho[0], -0.1]])
    return open_loop_delay_system(A, np.zeros((2, 2)), B=[[1.0], [0.0]], C=[[1.0, 0.0]])


@pytest.fixture
def memory(monkeypatch):
    """Witnesses in memory only (clear_memory then forgets every one)."""
    monkeypatch.delenv("LPVCTRL_CACHE_DIR", raising=False)
    witness.clear_memory()
    before = witness.use_folder(None)
    yield
    witness.use_folder(before)
    witness.clear_memory()


def test_a_failed_reduced_form_falls_back_to_theta_het_and_is_remembered(memory, monkeypatch):
    real = analysis.solve
    calls = []

    def solve(prob, solver, **kw):  # the first solve (the reduced form's) breaks down
        calls.append(solver)
        if len(calls) == 1:
            raise Infeasible("planted breakdown", status="solver_error")
        return real(prob, solver, **kw)

    monkeypatch.setattr(analysis, "solve", solve)
    r = _first_order(fallback=())
    assert r.form == "schur" and r.holds and len(calls) == 2
    direct = _first_order(fallback=(), form="schur")  # the same Theta_het problem: its witness
    assert direct.report.solver == "witness" and direct.gamma == r.gamma and len(calls) == 2
    # again: the reduced form is skipped at once (its failure marker), Theta_het answered by its witness
    again = _first_order(fallback=())
    assert again.form == "schur" and again.report.solver == "witness" and again.gamma == r.gamma
    assert len(calls) == 2
    # without the marker the reduced form is solved, and gives the same gamma to solver accuracy
    witness.clear_memory()
    fresh = _first_order(fallback=())
    assert fresh.form == "reduced" and len(calls) == 3 and fresh.gamma == pytest.approx(r.gamma, rel=1e-5)


def test_box_retry_with_a_larger_margin_keeps_the_better_certificate(memory, monkeypatch):
    kw = dict(region="box", box=([-1.0], [1.0]), form="schur")
    plain = analyze(_rotation, None, np.zeros((1, 1)), (0.0,), 0.0, **kw)
    assert plain.gamma == pytest.approx(10.0, rel=1e-3) and plain.holds
    margins = []
    real_solve = analysis._AnalysisProblem.solve

    def solve(self):
        margins.append(self.eps)
        return real_solve(self)

    monkeypatch.setattr(analysis._AnalysisProblem, "solve", solve)
    # planted: every solve at the first margin asks for the retry, as one whose curvature holds
    # only to solver accuracy does
    monkeypatch.setattr(analysis._AnalysisProblem, "wants_larger_margin", lambda self, tried: self.eps < 1e-6)
    witness.clear_memory()
    r = analyze(_rotation, None, np.zeros((1, 1)), (0.0,), 0.0, **kw)
    assert margins == [1e-7, 1e-6]
    # the larger margin's certificate is valid but not better: the first one is kept, and both
    # problems are answered from their witnesses afterwards
    assert r.gamma == plain.gamma and r.holds and r.report.solver != "witness"
    again = analyze(_rotation, None, np.zeros((1, 1)), (0.0,), 0.0, **kw)
    assert again.report.solver == "witness" and again.gamma == plain.gamma and margins == [1e-7, 1e-6]
    wide = analyze(_rotation, None, np.zeros((1, 1)), (0.0,), 0.0, eps=1e-6, **kw)
    assert wide.report.solver == "witness" and wide.gamma >= plain.gamma and margins == [1e-7, 1e-6]
    # a larger margin with no certificate ends the retries: the first solution is kept
    witness.clear_memory()
    margins.clear()
    real_problem_solve = solve

    def solve_or_fail(self):
        if self.eps > 1e-7:
            margins.append(self.eps)
            raise Infeasible("planted: infeasible at the larger margin")
        return real_problem_solve(self)

    monkeypatch.setattr(analysis._AnalysisProblem, "solve", solve_or_fail)
    kept = analyze(_rotation, None, np.zeros((1, 1)), (0.0,), 0.0, **kw)
    assert margins == [1e-7, 1e-6] and kept.gamma == plain.gamma and kept.holds
