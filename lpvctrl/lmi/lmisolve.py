"""LMI problems handed to Clarabel or SDPA as problem data, without cvxpy's reduction chain.

A problem is ``minimise c^T x`` subject to LMIs ``f0 + sum_k x_k F_k <= -margin I`` (the
(f0, F) pairs of :func:`lpvctrl.lmi.affine.lmi_coefficients`) and linear rows ``a^T x >= b``.
Clarabel's standard form is ``A x + s = b, s in K``; a PSD block is vectorised as its upper
triangle, column by column, off-diagonal entries scaled by sqrt(2) (Clarabel's
PSDTriangleConeT). The result is the solver's x; callers re-check every LMI with numpy.

A problem met again (the same numbers: every LMI, margin, linear row, the objective and the
settings) is answered from the witness store (:mod:`lpvctrl.lmi.witness`) when its stored x
satisfies every LMI and row here (numpy eigenvalues, no solver); the callers' own re-checks run
on it as on a solved x. Only solved x's are stored.

:meth:`LMIProblem.solve_sdpa` hands the same data to SDPA (sdpap's CLP form ``A x - b in J``
with x free, converted to SeDuMi's dual form as sdpap converts it): the synthesis's path with the
default solver, which then needs neither cvxpy's import
(about 1 s, scipy.stats included) nor its canonicalisation; its status is judged as
:func:`lpvctrl.lmi.solvers.solve` judges cvxpy's, and it is interruptible in the same way.
"""

from __future__ import annotations

import os
import threading
import time
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from lpvctrl.lmi.solvers import Infeasible, SolveReport, SolverFailed

__all__ = ["LMIProblem", "DirectReport", "svec_matrix", "DEFAULT_SETTINGS", "SDPA_STATUS"]

#: SDPA's phase value -> the status words of cvxpy's SDPA interface (so that a direct solve and a
#: solve through cvxpy are judged alike; tests/test_lmisolve_sdpa.py solves both)
SDPA_STATUS = {"pdOPT": "optimal", "pFEAS": "optimal_inaccurate", "dFEAS": "optimal_inaccurate",
               "pdFEAS": "optimal_inaccurate", "pdINF": "infeasible", "pFEAS_dINF": "unbounded",
               "pINF_dFEAS": "infeasible", "pUNBD": "unbounded", "dUNBD": "infeasible", "noINFO": "solver_error"}
#: SDPA's phase for the SeDuMi form it solves -> the phase for its dual, the LMI problem here
#: (the flips of sdpap.solve's own conversion)
_SEDUMI_DUAL_PHASE = {"noINFO": "noINFO", "pFEAS": "dFEAS", "dFEAS": "pFEAS", "pdFEAS": "pdFEAS", "pdINF": "pdINF",
                      "pFEAS_dINF": "pINF_dFEAS", "pINF_dFEAS": "pFEAS_dINF", "pdOPT": "pdOPT", "pUNBD": "dUNBD",
                      "dUNBD": "pUNBD"}

#: Clarabel settings of every direct solve (``settings`` of :meth:`LMIProblem.solve` override
#: them): faer's supernodal factorisation of the KKT system, whose dense blocks (one per PSD cone)
#: QDLDL factors entry by entry (the unicycle's held-loop certificate: 55 s with faer on 2
#: threads, QDLDL several times longer: bench/bench_certificate.py)
#: how far a stored witness may sit outside an LMI (relative to the LMI's largest entry) and still
#: answer the problem it was stored for: a solver's accuracy, not a margin
WITNESS_RTOL = 1e-7

DEFAULT_SETTINGS = {"direct_solve_method": "faer", "max_threads": max(1, min(4, os.cpu_count() or 1))}

_SVEC_CACHE: dict[int, sparse.csr_matrix] = {}


def svec_matrix(m: int) -> sparse.csr_matrix:
    """S (m (m + 1) / 2, m * m) with S @ vec_rowmajor(M) = Clarabel's svec of a symmetric M."""
    S = _SVEC_CACHE.get(m)
    if S is None:
        rows, cols, vals = [], [], []
        k = 0
        for j in range(m):
            for i in range(j + 1):
                if i == j:
                    rows.append(k), cols.append(i * m + j), vals.append(1.0)
                else:  # sqrt(2) M_ij from the average of both triangles (M is symmetric up to rounding)
                    w = np.sqrt(2.0) / 2
                    rows += [k, k]
                    cols += [i * m + j, j * m + i]
                    vals += [w, w]
                k += 1
        S = sparse.csr_matrix((vals, (rows, cols)), shape=(k, m * m))
        _SVEC_CACHE[m] = S
    return S


@dataclass
class DirectReport:
    solver: str
    status: str
    inaccurate: bool
    iterations: int
    solve_time: float
    setup_time: float
    from_witness: bool = False  #: answered by a stored witness (re-checked here), not solved


class LMIProblem:
    """Collects LMIs and linear rows over an n-vector x, then solves with Clarabel directly."""

    def __init__(self, n: int):
        self.n = n
        self._raw: list[tuple[np.ndarray, sparse.csr_matrix]] = []  # (f0 + margin I, F): the witness re-check
        self._lin_A: list[np.ndarray] = []
        self._lin_b: list[float] = []
        self._eq_A: list[np.ndarray] = []
        self._eq_b: list[float] = []

    def add_lmi(self, f0: np.ndarray, F: sparse.spmatrix, margin: float = 0.0) -> None:
        """f0 + sum_k x_k F_k <= -margin I; F (n, m * m) sparse, row k = vec(F_k) (row-major)."""
        self._raw.append((f0 + margin * np.eye(f0.shape[0]), sparse.csr_matrix(F)))

    def add_linear(self, a: np.ndarray, b: float) -> None:
        """a^T x >= b."""
        self._lin_A.append(np.asarray(a, float))
        self._lin_b.append(float(b))

    def add_equality(self, a: np.ndarray, b: float) -> None:
        """a^T x + b == 0 (solve_sdpa only; the Clarabel path refuses a problem with one)."""
        self._eq_A.append(np.asarray(a, float))
        self._eq_b.append(float(b))

    def key(self, c: np.ndarray, settings: dict) -> str:
        """sha256 over the problem's numbers (the witness store's key)."""
        from lpvctrl.lmi.witness import ProblemKey

        k = ProblemKey("lmiproblem", self.n, np.asarray(c, float), sorted(settings.items()))
        for f0m, F in self._raw:
            k.add(f0m, F)
        for a, b in zip(self._lin_A, self._lin_b):
            k.add(a, b)
        for a, b in zip(self._eq_A, self._eq_b):
            k.add("eq", a, b)
        return k.hexdigest()

    def satisfied(self, x: np.ndarray, rtol: float = WITNESS_RTOL) -> bool:
        """Every LMI f0 + sum x_k F_k <= -margin I and every row a^T x >= b at x (numpy), each to
        ``rtol`` times its largest entry (the accuracy a solved x has: an optimum lies on the
        boundary; the callers' certificates re-check strictly)."""
        x = np.asarray(x, float)
        if x.shape != (self.n,) or not np.all(np.isfinite(x)):
            return False
        for f0m, F in self._raw:
            M = f0m + (F.T @ x).reshape(f0m.shape)
            if np.linalg.eigvalsh(0.5 * (M + M.T))[-1] > rtol * max(1.0, float(np.abs(M).max())):
                return False
        return all(float(a @ x) >= b - rtol * max(1.0, abs(b)) for a, b in zip(self._lin_A, self._lin_b)) and \
            all(abs(float(a @ x) + b) <= rtol * max(1.0, abs(b), float(np.abs(a).max())) for a, b in zip(self._eq_A, self._eq_b))

    def solve(self, c: np.ndarray, *, label: str = "LMI problem", **settings) -> tuple[np.ndarray, DirectReport]:
        """x minimising c^T x (Clarabel, ``settings`` on its DefaultSettings), or a stored witness of
        the same problem that satisfies it. Raises Infeasible / SolverFailed."""
        from lpvctrl.lmi import witness

        t0 = time.perf_counter()
        key = self.key(c, settings) if witness.enabled() else None
        known = witness.lookup(key, self.n) if key is not None else None
        if known is not None and self.satisfied(known.x):
            return known.x, DirectReport(known.solver, known.status, known.inaccurate, 0, 0.0,
                                         time.perf_counter() - t0, from_witness=True)
        x, rep = self._solve(c, label, settings, t0)
        if key is not None:
            witness.store(key, x, rep.solver, rep.status, rep.inaccurate)
        return x, rep

    def _solve(self, c, label, settings, t0):
        import clarabel

        if self._eq_A:
            raise ValueError(f"{label}: equality rows are solved by solve_sdpa only")
        blocks, rhs, cones = [], [], []
        if self._lin_A:
            blocks.append(sparse.csc_matrix(-np.array(self._lin_A)))
            rhs.append(-np.array(self._lin_b))
            cones.append(clarabel.NonnegativeConeT(len(self._lin_b)))
        for f0m, F in self._raw:
            m = f0m.shape[0]
            S = svec_matrix(m)
            blocks.append((S @ F.T).tocsc())  # (T, n): s = b - A x = -svec(f0 + margin I + sum x F)
            rhs.append(-(S @ f0m.reshape(-1)))
            cones.append(clarabel.PSDTriangleConeT(m))
        A = sparse.vstack(blocks, format="csc")
        b = np.concatenate(rhs)
        P = sparse.csc_matrix((self.n, self.n))
        st = clarabel.DefaultSettings()
        st.verbose = False
        for k, v in DEFAULT_SETTINGS.items():
            setattr(st, k, v)
        for k, v in settings.items():
            setattr(st, k, v)
        solver = clarabel.DefaultSolver(P, np.asarray(c, float), A, b, cones, st)
        setup = time.perf_counter() - t0
        sol = solver.solve()
        status = str(sol.status)
        rep = DirectReport("CLARABEL (direct)", status, status == "AlmostSolved", int(sol.iterations),
                           float(sol.solve_time), setup)
        if status in ("PrimalInfeasible", "AlmostPrimalInfeasible", "DualInfeasible", "AlmostDualInfeasible"):
            raise Infeasible(f"{label}: Clarabel reports {status}", status=status)
        if status not in ("Solved", "AlmostSolved"):
            raise SolverFailed(f"{label}: Clarabel stopped with status {status}", status=status)
        return np.asarray(sol.x, float), rep

    def to_cvxpy(self, x, c: np.ndarray, c0: float = 0.0):
        """The same problem in cvxpy over its variable ``x``: minimise c^T x + c0 (for the solvers
        that are not handed the data; cvxpy is imported here)."""
        import cvxpy as cp

        from lpvctrl.lmi.affine import lmi_constraint

        cons = [lmi_constraint(x, f0m, F, 0.0) for f0m, F in self._raw]
        cons += [a @ x >= b for a, b in zip(self._lin_A, self._lin_b)]
        cons += [a @ x + b == 0 for a, b in zip(self._eq_A, self._eq_b)]
        return cp.Problem(cp.Minimize(np.asarray(c, float) @ x + c0), cons)

    def clp_data(self):
        """(A, b, f, l, s): the problem as ``A x - b in J`` with J = {0}^f x R^l_+ x the PSD cones of
        sizes s (full m * m blocks, vec column by column), x free: an equality a^T x + b == 0 is
        (a, -b), a linear row a^T x >= b is (a, b), an LMI f0 + margin I + sum x_k F_k <= 0 is
        -(f0 + margin I + sum x_k F_k) >= 0."""
        rows, rhs = [], []
        if self._eq_A:
            rows.append(sparse.csr_matrix(np.array(self._eq_A)))
            rhs.append(-np.array(self._eq_b))
        if self._lin_A:
            rows.append(sparse.csr_matrix(np.array(self._lin_A)))
            rhs.append(np.array(self._lin_b))
        sizes = []
        for f0m, F in self._raw:
            m = f0m.shape[0]
            rows.append(-(F.T.tocsr()))  # (m * m, n); F_k symmetric: row- and column-major vec agree
            rhs.append(f0m.T.reshape(-1))
            sizes.append(m)
        A = sparse.vstack(rows, format="csc") if rows else sparse.csc_matrix((0, self.n))
        b = np.concatenate(rhs) if rhs else np.zeros(0)
        return A, b, len(self._eq_b), len(self._lin_b), sizes

    def solve_sdpa(self, c: np.ndarray, *, label: str = "LMI problem", progress: bool = False,
                   **opts) -> tuple[np.ndarray, SolveReport]:
        """x minimising c^T x with SDPA (sdpap), ``opts`` over :data:`lpvctrl.lmi.solvers.SOLVER_LIMITS`;
        (x, SolveReport) as :func:`lpvctrl.lmi.solvers.solve` reports (status in cvxpy's words,
        the iterations parsed from SDPA's log). Raises Infeasible / Inaccurate / SolverFailed as
        that function does. Not answered from the witness store (the synthesis has its own cache)."""
        from lpvctrl.lmi import solvers as sv

        t0 = time.perf_counter()
        A, b, n_eq, n_lin, sizes = self.clp_data()
        opts = {**sv.SOLVER_LIMITS["SDPA"], **opts, "print": "display"}
        c = np.asarray(c, float).reshape(-1)
        if c.shape != (self.n,):
            raise ValueError(f"{label}: the objective has {c.size} entries, the problem {self.n} variables")

        def job():
            # sdpap.solve converts this CLP form (x free) to SeDuMi's dual form, A2 = -A^T, c2 = -b,
            # b2 = -c, K2 = J, solves, and then recomputes feasibility errors with ARPACK (0.4 s of a
            # 2 s VTOL synthesis, never used: the callers re-check the LMIs). Without equality rows
            # the same conversion is done here and SDPA called on it; SDPA's phase is that of the
            # SeDuMi form, whose dual is this problem: flipped as sdpap flips it. With equality rows
            # (free SeDuMi variables, which sdpap splits) sdpap.solve does it all.
            import sdpap
            from sdpap.param import param
            from sdpap.sdpacall import sdpacall
            from sdpap.symcone import SymCone

            with warnings.catch_warnings(record=True) as caught:  # (in the child too: they come back)
                warnings.simplefilter("always")
                if n_eq:
                    xs, _, info, _, _ = sdpap.solve(A, b, c, SymCone(f=self.n), SymCone(f=n_eq, l=n_lin, s=tuple(sizes)),
                                                    dict(opts))
                    phase = str(info["phasevalue"])
                else:
                    option = param(dict(opts), sdpacall.get_backend_info()["gmp"])
                    _, xs, _, info = sdpacall.solve_sdpa((-A.T).tocsc(), sparse.csc_matrix(-c.reshape(-1, 1)),
                                                         sparse.csc_matrix(-b.reshape(-1, 1)),
                                                         SymCone(l=n_lin, s=tuple(sizes)), option)
                    phase = _SEDUMI_DUAL_PHASE.get(str(info["phasevalue"]), "noINFO")
            x = np.asarray(xs.toarray(), float).reshape(-1)
            return x, phase, float(c @ x), [str(w.message) for w in caught]

        setup = time.perf_counter() - t0
        cap = sv._FdCapture(sv._ITER_PATTERNS.get("SDPA"), progress, label)
        with sv._interruptible(label, "SDPA"), cap:
            if sv._exit_mode() and hasattr(os, "fork") and threading.current_thread() is threading.main_thread():
                x, phase, obj, said_warnings = sv.run_in_child(job)  # SDPA holds the GIL: Ctrl-C is the parent's
            else:
                x, phase, obj, said_warnings = job()
        wall = time.perf_counter() - t0
        status = SDPA_STATUS.get(phase, "solver_error")
        if status == "solver_error":  # as solvers.solve treats cvxpy's SolverError
            words = sv._solver_words(cap.lines)
            raise Infeasible(f"{label}: solver SDPA failed (phase {phase}{'; ' + words if words else ''}); "
                             "treated as infeasible", status="solver_error")
        sv.judge(label, "SDPA", status, cap.history[-1][0] if cap.history else None, opts, cap.lines, wall)
        if not np.all(np.isfinite(x)):
            raise SolverFailed(f"{label}: solver SDPA returned a non-finite x (phase {phase})", status=status)
        return x, SolveReport(solver="SDPA", status=status, inaccurate=status == "optimal_inaccurate",
                              solve_time=wall - setup, compile_time=setup, objective=obj, history=cap.history,
                              warnings=said_warnings)
