"""LMI problems handed to Clarabel as problem data, without cvxpy's reduction chain.

A problem is ``minimise c^T x`` subject to LMIs ``f0 + sum_k x_k F_k <= -margin I`` (the
(f0, F) pairs of :func:`lpvctrl.lmi.affine.lmi_coefficients`) and linear rows ``a^T x >= b``.
Clarabel's standard form is ``A x + s = b, s in K``; a PSD block is vectorised as its upper
triangle, column by column, off-diagonal entries scaled by sqrt(2) (Clarabel's
PSDTriangleConeT). The result is the solver's x; callers re-check every LMI with numpy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from lpvctrl.lmi.solvers import Infeasible, SolverFailed

__all__ = ["LMIProblem", "DirectReport", "svec_matrix"]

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


class LMIProblem:
    """Collects LMIs and linear rows over an n-vector x, then solves with Clarabel directly."""

    def __init__(self, n: int):
        self.n = n
        self._psd: list[tuple[int, sparse.csr_matrix, np.ndarray]] = []
        self._lin_A: list[np.ndarray] = []
        self._lin_b: list[float] = []

    def add_lmi(self, f0: np.ndarray, F: sparse.spmatrix, margin: float = 0.0) -> None:
        """f0 + sum_k x_k F_k <= -margin I; F (n, m * m) sparse, row k = vec(F_k) (row-major)."""
        m = f0.shape[0]
        S = svec_matrix(m)
        A = (S @ sparse.csr_matrix(F).T).tocsc()  # (T, n): s = b - A x = -svec(f0 + margin I + sum x F)
        b = -(S @ (f0 + margin * np.eye(m)).reshape(-1))
        self._psd.append((m, A, b))

    def add_linear(self, a: np.ndarray, b: float) -> None:
        """a^T x >= b."""
        self._lin_A.append(np.asarray(a, float))
        self._lin_b.append(float(b))

    def solve(self, c: np.ndarray, *, label: str = "LMI problem", **settings) -> tuple[np.ndarray, DirectReport]:
        import clarabel

        t0 = time.perf_counter()
        blocks, rhs, cones = [], [], []
        if self._lin_A:
            blocks.append(sparse.csc_matrix(-np.array(self._lin_A)))
            rhs.append(-np.array(self._lin_b))
            cones.append(clarabel.NonnegativeConeT(len(self._lin_b)))
        for m, A, b in self._psd:
            blocks.append(A)
            rhs.append(b)
            cones.append(clarabel.PSDTriangleConeT(m))
        A = sparse.vstack(blocks, format="csc")
        b = np.concatenate(rhs)
        P = sparse.csc_matrix((self.n, self.n))
        st = clarabel.DefaultSettings()
        st.verbose = False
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
