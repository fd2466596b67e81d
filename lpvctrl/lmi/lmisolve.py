"""LMI problems handed to Clarabel as problem data, without cvxpy's reduction chain.

A problem is ``minimise c^T x`` subject to LMIs ``f0 + sum_k x_k F_k <= -margin I`` (the
(f0, F) pairs of :func:`lpvctrl.lmi.affine.lmi_coefficients`) and linear rows ``a^T x >= b``.
Clarabel's standard form is ``A x + s = b, s in K``; a PSD block is vectorised as its upper
triangle, column by column, off-diagonal entries scaled by sqrt(2) (Clarabel's
PSDTriangleConeT). The result is the solver's x; callers re-check every LMI with numpy.

A problem met again (the same numbers: every LMI, margin, linear row, the objective and the
settings) is answered from the witness store (:mod:`lpvctrl.lmi.witness`) when its stored x
satisfies every LMI and row here (numpy eigenvalues, no solver); the callers' own re-checks run
on it as on a solved x. Only solved x's are stored.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np
from scipy import sparse

from lpvctrl.lmi.solvers import Infeasible, SolverFailed

__all__ = ["LMIProblem", "DirectReport", "svec_matrix", "DEFAULT_SETTINGS"]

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
        self._psd: list[tuple[int, sparse.csr_matrix, np.ndarray]] = []
        self._raw: list[tuple[np.ndarray, sparse.csr_matrix]] = []  # (f0 + margin I, F): the witness re-check
        self._lin_A: list[np.ndarray] = []
        self._lin_b: list[float] = []

    def add_lmi(self, f0: np.ndarray, F: sparse.spmatrix, margin: float = 0.0) -> None:
        """f0 + sum_k x_k F_k <= -margin I; F (n, m * m) sparse, row k = vec(F_k) (row-major)."""
        m = f0.shape[0]
        S = svec_matrix(m)
        A = (S @ sparse.csr_matrix(F).T).tocsc()  # (T, n): s = b - A x = -svec(f0 + margin I + sum x F)
        f0m = f0 + margin * np.eye(m)
        b = -(S @ f0m.reshape(-1))
        self._psd.append((m, A, b))
        self._raw.append((f0m, sparse.csr_matrix(F)))

    def add_linear(self, a: np.ndarray, b: float) -> None:
        """a^T x >= b."""
        self._lin_A.append(np.asarray(a, float))
        self._lin_b.append(float(b))

    def key(self, c: np.ndarray, settings: dict) -> str:
        """sha256 over the problem's numbers (the witness store's key)."""
        from lpvctrl.lmi.witness import ProblemKey

        k = ProblemKey("lmiproblem", self.n, np.asarray(c, float), sorted(settings.items()))
        for f0m, F in self._raw:
            k.add(f0m, F)
        for a, b in zip(self._lin_A, self._lin_b):
            k.add(a, b)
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
        return all(float(a @ x) >= b - rtol * max(1.0, abs(b)) for a, b in zip(self._lin_A, self._lin_b))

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
