"""Pattern matrices and their common orthogonal diagonalisation (MATH §1.4, §6.1).

A *pattern family* is the set L = {P^1, ..., P^m} of N x N interconnection matrices among which
the network switches. Assumption 2.2 asks for symmetric, pairwise-commuting matrices; then one
real orthogonal U diagonalises all of them and the modal coordinates do not depend on sigma.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "PatternFamily",
    "circulant",
    "circulant_eigenvalues",
    "normalized_laplacian",
    "common_diagonalizer",
    "ring_family",
]

SYM_TOL = 1e-9
COMMUTE_TOL = 1e-8


def circulant(N: int, sigma: int, *, sparse: bool = False):
    """The sigma-neighbour ring matrix of the paper's (45), shape (N, N): the one ring builder
    (dense numpy array, or with ``sparse=True`` a scipy CSR array for large N).

    First row ``[1, -1/(2 sigma) (sigma times), 0, ..., 0, -1/(2 sigma) (sigma times)]``; agent i
    talks to sigma neighbours on each side. Requires ``1 <= sigma <= (N - 1) // 2`` so that the
    2 sigma neighbours are distinct. Eigenvalues :func:`circulant_eigenvalues` lie in [0, 2].
    """
    if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 3:
        raise ValueError(f"circulant: N must be an integer >= 3, got {N!r}")
    if isinstance(sigma, bool) or not isinstance(sigma, (int, np.integer)) or not 1 <= sigma <= (N - 1) // 2:
        raise ValueError(
            f"circulant: sigma must be an integer in [1, {(N - 1) // 2}] for N = {N}, got {sigma!r}"
        )
    i = np.arange(N)
    offsets = [0] + [sgn * l for l in range(1, sigma + 1) for sgn in (1, -1)]
    vals = [1.0] + [-1.0 / (2 * sigma)] * (2 * sigma)
    rows = np.concatenate([i] * len(offsets))
    cols = np.concatenate([(i + o) % N for o in offsets])
    data = np.concatenate([np.full(N, v) for v in vals])
    if sparse:
        import scipy.sparse as sp

        return sp.csr_array((data, (rows, cols)), shape=(N, N))
    out = np.zeros((N, N))
    out[rows, cols] = data
    return out


def circulant_eigenvalues(N: int, sigma: int) -> np.ndarray:
    """Closed-form eigenvalues (N,) of :func:`circulant`: 1 - (1/sigma) sum_l cos(2 pi k l / N)."""
    k = np.arange(N)[:, None]
    l = np.arange(1, sigma + 1)[None, :]
    return 1.0 - np.cos(2 * np.pi * k * l / N).sum(axis=1) / sigma


def normalized_laplacian(adjacency: np.ndarray) -> np.ndarray:
    """Symmetric normalised Laplacian ``I - D^{-1/2} A D^{-1/2}`` of an undirected graph.

    adjacency: (N, N) symmetric, non-negative, zero diagonal, every node with at least one edge.
    For a d-regular graph this is ``I - A/d``, the form of the paper's P-matrices. Spectrum in [0, 2].
    """
    A = np.asarray(adjacency, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"adjacency: expected a square (N, N) array, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError("adjacency: expected finite entries, got NaN or inf")
    if np.any(A < 0):
        raise ValueError("adjacency: expected non-negative weights, got a negative entry")
    if not np.allclose(A, A.T, atol=SYM_TOL):
        raise ValueError("adjacency: expected a symmetric matrix (undirected graph)")
    if np.any(np.diag(A) != 0):
        raise ValueError("adjacency: expected a zero diagonal (no self-loops)")
    deg = A.sum(axis=1)
    if np.any(deg <= 0):
        raise ValueError(f"adjacency: node {int(np.argmin(deg))} has no edge; every node needs one")
    d = 1.0 / np.sqrt(deg)
    return np.eye(A.shape[0]) - d[:, None] * A * d[None, :]


def common_diagonalizer(matrices: np.ndarray, rng: np.random.Generator | int | None = 0) -> np.ndarray:
    """One orthogonal U with U^T P U diagonal for every P in a commuting symmetric family.

    matrices: (m, N, N). Eigen-decomposes a random linear combination (MATH §1.4); with
    probability one its eigenvectors diagonalise every member. Raises if they do not.
    Returns U: (N, N).
    """
    mats = np.asarray(matrices, dtype=float)
    rng = np.random.default_rng(rng)
    scale = max(1.0, max(np.linalg.norm(P, 2) for P in mats))
    last = np.inf
    for _ in range(5):
        c = rng.standard_normal(mats.shape[0])
        _, U = np.linalg.eigh(np.tensordot(c, mats, axes=1))
        off = max(_offdiag_norm(U.T @ (P @ U)) for P in mats)
        if off <= 1e-8 * scale:
            return U
        last = off
    raise ValueError(
        f"patterns: no common orthogonal diagonaliser found (worst off-diagonal residual {last:.3g})"
    )


def _offdiag_norm(M: np.ndarray) -> float:
    """Frobenius norm of the off-diagonal part; M is a temporary and is overwritten."""
    np.fill_diagonal(M, 0.0)
    return float(np.linalg.norm(M))


@dataclass(frozen=True)
class PatternFamily:
    """A validated family of symmetric, pairwise-commuting pattern matrices.

    matrices: (m, N, N). names: one label per topology (defaults "P1".."Pm").
    Derived: U (N, N) orthogonal with U^T P^sigma U = diag(eigenvalues[sigma]);
    eigenvalues (m, N); lam_min, lam_max over the whole family.
    """

    matrices: np.ndarray
    names: tuple[str, ...] = ()
    U: np.ndarray = field(init=False, repr=False)
    eigenvalues: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        mats = np.asarray(self.matrices, dtype=float)
        if mats.ndim == 2:
            mats = mats[None]
        if mats.ndim != 3 or mats.shape[0] == 0:
            raise ValueError(
                f"patterns: expected a non-empty family of shape (m, N, N), got shape {np.shape(self.matrices)}"
            )
        m, N, N2 = mats.shape
        if N != N2:
            raise ValueError(f"patterns: each pattern matrix must be square, got {N}x{N2}")
        if not np.all(np.isfinite(mats)):
            raise ValueError("patterns: expected finite entries, got NaN or inf")
        for k, P in enumerate(mats):
            asym = float(np.max(np.abs(P - P.T)))
            if asym > SYM_TOL * max(1.0, float(np.max(np.abs(P)))):
                raise ValueError(
                    f"patterns: matrix {k} is not symmetric (max |P - P^T| = {asym:.3g}); Assumption 2.2 needs symmetric matrices"
                )
        worst, pair = 0.0, (0, 0)
        for i in range(m):
            for j in range(i + 1, m):
                c = float(np.linalg.norm(mats[i] @ mats[j] - mats[j] @ mats[i]))
                if c > worst:
                    worst, pair = c, (i, j)
        if worst > COMMUTE_TOL * max(1.0, float(np.max(np.abs(mats))) ** 2 * N):
            raise ValueError(
                f"patterns: the family does not commute (Assumption 2.2): worst commutator norm "
                f"||P{pair[0]} P{pair[1]} - P{pair[1]} P{pair[0]}|| = {worst:.3g}"
            )
        names = tuple(self.names) if self.names else tuple(f"P{k + 1}" for k in range(m))
        if len(names) != m:
            raise ValueError(f"patterns.names: expected {m} names, got {len(names)}")
        mats = 0.5 * (mats + np.transpose(mats, (0, 2, 1)))
        mats.setflags(write=False)
        U = common_diagonalizer(mats)
        eig = np.stack([np.sum(U * (P @ U), axis=0) for P in mats])  # diag(U^T P U) through BLAS
        eig[np.abs(eig) < 1e-12 * max(1.0, float(np.abs(eig).max()))] = 0.0  # exact zeros stay zeros
        U.setflags(write=False)
        eig.setflags(write=False)
        object.__setattr__(self, "matrices", mats)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "U", U)
        object.__setattr__(self, "eigenvalues", eig)

    @property
    def m(self) -> int:
        return self.matrices.shape[0]

    @property
    def N(self) -> int:
        return self.matrices.shape[1]

    @property
    def lam_min(self) -> float:
        return float(self.eigenvalues.min())

    @property
    def lam_max(self) -> float:
        return float(self.eigenvalues.max())

    def neighbours(self, sigma: int) -> list[np.ndarray]:
        """For topology sigma: for each agent i the indices j with P^sigma_ij != 0 (i included)."""
        P = self.matrices[sigma]
        return [np.flatnonzero(P[i]) for i in range(self.N)]


def ring_family(N: int, sigmas: tuple[int, ...] | None = None) -> PatternFamily:
    """All sigma-neighbour circulants (45) for N agents (sigma = 1..(N-1)//2 by default)."""
    if sigmas is None:
        sigmas = tuple(range(1, (N - 1) // 2 + 1))
    return PatternFamily(np.stack([circulant(N, s) for s in sigmas]), tuple(f"sigma={s}" for s in sigmas))
