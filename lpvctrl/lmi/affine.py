"""Vectorised LMI building: one decision vector, each LMI as ``F0 + sum_k x_k F_k``.

An LMI written once as a numpy function of the variables (affine in them) is turned into its
coefficient matrices by evaluating it on a batch: the zero point and every unit vector at once.
cvxpy then sees a single ``F @ x + f0`` per LMI instead of a tree of small blocks, which keeps
the problem build fast, and the very same numpy function re-checks the solution afterwards.

Shapes: a batch of B points gives every variable a leading axis, e.g. X: (B, n, n), and
scalars (B, 1, 1). Constants broadcast.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import sparse

if TYPE_CHECKING:  # cvxpy is imported by lmi_constraint, when a cvxpy problem is built
    import cvxpy as cp

__all__ = ["VarLayout", "tr", "bblock", "lmi_coefficients", "lmi_constraint"]


def tr(M: np.ndarray) -> np.ndarray:
    """Transpose of the last two axes (batched or not)."""
    return np.swapaxes(M, -1, -2)


def bblock(rows: list[list[np.ndarray]]) -> np.ndarray:
    """np.block for batched blocks: each entry (p, q) or (B, p, q); returns (B, P, Q) or (P, Q)."""
    batch = max((np.ndim(b) == 3 and b.shape[0]) or 1 for r in rows for b in r)
    batched = any(np.ndim(b) == 3 for r in rows for b in r)
    out_rows = []
    for r in rows:
        cells = [np.broadcast_to(b, (batch, *np.shape(b)[-2:])) if batched else np.asarray(b) for b in r]
        out_rows.append(np.concatenate(cells, axis=-1))
    return np.concatenate(out_rows, axis=-2)


@dataclass
class VarLayout:
    """Named decision variables packed into one vector.

    spec: list of (name, shape, symmetric) where name may be "Pt[2]" style for lists;
    symmetric variables use their upper triangle (n (n + 1) / 2 entries).
    """

    spec: list[tuple[str, tuple[int, ...], bool]]

    def __post_init__(self) -> None:
        self.offsets = []
        k = 0
        for name, shape, sym in self.spec:
            size = shape[0] * (shape[0] + 1) // 2 if sym else int(np.prod(shape)) if shape else 1
            self.offsets.append((k, size))
            k += size
        self.size = k

    def unpack(self, x: np.ndarray) -> dict:
        """x: (size,) or (B, size) -> dict name -> array (shape) or (B, *shape); lists for "name[i]"."""
        x = np.asarray(x, dtype=float)
        batched = x.ndim == 2
        X = x if batched else x[None]
        B = X.shape[0]
        out: dict = {}
        for (name, shape, sym), (k, size) in zip(self.spec, self.offsets):
            seg = X[:, k : k + size]
            if sym:
                n = shape[0]
                iu = np.triu_indices(n)
                M = np.zeros((B, n, n))
                M[:, iu[0], iu[1]] = seg
                M[:, iu[1], iu[0]] = seg
            elif not shape:
                M = seg.reshape(B, 1, 1)
            else:
                M = seg.reshape(B, *shape)
            val = M if batched else M[0]
            if "[" in name:
                base, idx = name[:-1].split("[")
                lst = out.setdefault(base, [])
                assert int(idx) == len(lst)
                lst.append(val)
            else:
                out[name] = val
        return out

    def basis(self) -> np.ndarray:
        """The batch [0; e_1; ...; e_size]: (size + 1, size)."""
        return np.vstack([np.zeros(self.size), np.eye(self.size)])

    def basis_chunks(self, rows: int = 64) -> list[dict]:
        """The basis batch unpacked in chunks of ``rows`` points (bounded memory per evaluation)."""
        B = self.basis()
        return [self.unpack(B[i : i + rows]) for i in range(0, B.shape[0], rows)]


def lmi_coefficients(fun, layout: VarLayout, chunks: list[dict] | None = None) -> tuple[np.ndarray, sparse.csr_matrix]:
    """Coefficients of an affine symmetric matrix function of the variables.

    Returns f0 (m, m) and F, a sparse (size, m * m) matrix whose row k is vec(F_k): the function
    is evaluated on the basis batch chunk by chunk (``layout.basis_chunks()``, reusable across
    LMIs), and entries that do not depend on x_k come out exactly zero and are not stored.
    """
    chunks = layout.basis_chunks() if chunks is None else chunks
    f0, rows = None, []
    for vals in chunks:
        M = fun(vals)
        M = 0.5 * (M + tr(M))
        if f0 is None:
            f0 = M[0].copy()
            M = M[1:]
        rows.append(sparse.csr_matrix((M - f0[None]).reshape(M.shape[0], -1)))
    return f0, sparse.vstack(rows, format="csr")


def lmi_constraint(x: cp.Variable, f0: np.ndarray, F: sparse.csr_matrix, margin: float = 0.0) -> cp.Constraint:
    """The cvxpy constraint ``f0 + sum_k x_k F_k  <=  -margin I`` (negative semidefinite);
    F as returned by :func:`lmi_coefficients`."""
    import cvxpy as cp

    m = f0.shape[0]
    expr = cp.reshape(F.T @ x + (f0 + margin * np.eye(m)).reshape(m * m), (m, m), order="C")
    return expr << 0
