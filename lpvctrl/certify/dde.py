"""Frozen-parameter analysis of a linear delay system xi' = A1 xi + A2 xi(t - tau).

- :func:`characteristic_roots`: the rightmost roots of det(s I - A1 - A2 e^{-s tau}) by spectral
  (Chebyshev) collocation of the infinitesimal generator on [-tau, 0] (Breda, Maset & Vermiglio).
- :func:`hinf_sweep`: the peak over frequency of the largest singular value of the delay transfer
  matrix G(jw) = (C1 + C2 e^{-jw tau}) (jw I - A1 - A2 e^{-jw tau})^{-1} B + D.
"""

from __future__ import annotations

import numpy as np

from lpvctrl.model.modal import ClosedLoop

__all__ = ["cheb", "characteristic_roots", "spectral_abscissa", "spectral_abscissa_many", "hinf_sweep", "hinf_sweep_many"]


def cheb(M: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev points x_k = cos(k pi / M), k = 0..M, on [-1, 1] and the differentiation matrix (M+1, M+1)."""
    if M < 1:
        raise ValueError(f"cheb: expected M >= 1, got {M}")
    k = np.arange(M + 1)
    x = np.cos(np.pi * k / M)
    c = np.where((k == 0) | (k == M), 2.0, 1.0) * (-1.0) ** k
    X = x[:, None] - x[None, :]
    Dm = (c[:, None] / c[None, :]) / (X + np.eye(M + 1))
    Dm -= np.diag(Dm.sum(axis=1))
    return x, Dm


def _delayed_basis(A2: np.ndarray) -> np.ndarray:
    """Orthonormal basis V (d, r) of the row space of every A2 in the batch (B, d, d): A2 = A2 V V^T.

    Only v = V^T xi enters the delayed term, so only its history needs discretising (see
    :func:`_generators`). Directions with singular values below 1e-13 of the largest are dropped."""
    d = A2.shape[-1]
    _, s, Vt = np.linalg.svd(A2.reshape(-1, d), full_matrices=False)
    if s.size == 0 or s[0] == 0.0:
        return np.zeros((d, 0))
    return Vt[s > 1e-13 * s[0]].T


def _generators(A1: np.ndarray, A2: np.ndarray, taus: np.ndarray, M: int) -> np.ndarray:
    """The discretised infinitesimal generators (B, d + r M, d + r M) for taus > 0.

    State: xi(0) and the delayed coordinates v = V^T xi at the Chebyshev nodes theta_1..theta_M of
    [-tau, 0) (theta_M = -tau). Row block 0 is the equation xi' = A1 xi + (A2 V) v(theta_M); the
    others differentiate the interpolant through (V^T xi(0), v_1..v_M). The full collocation of
    every coordinate of xi (Breda, Maset & Vermiglio) is block triangular in the basis (V, W) with
    A2 W = 0: its W-history is driven but drives nothing, so its spectrum is this matrix's plus
    eig(D_M[1:, 1:] 2 / tau) repeated d - r times, the collocation's own spurious modes. Dropping
    them changes no characteristic-root approximation and shrinks the eigenvalue problem from
    d (M + 1) to d + r M rows (VTOL closed loop: 136 -> 72)."""
    B, d = A1.shape[0], A1.shape[1]
    V = _delayed_basis(A2)
    r = V.shape[1]
    _, Dm = cheb(M)
    m = d + r * M
    G = np.zeros((B, m, m))
    G[:, :d, :d] = A1
    if r == 0:
        return G[:, :d, :d]
    scale = (2.0 / taus)[:, None, None]
    G[:, :d, d + (M - 1) * r:] = A2 @ V
    G[:, d:, :d] = np.kron(Dm[1:, :1], V.T)[None] * scale
    G[:, d:, d:] = np.kron(Dm[1:, 1:], np.eye(r))[None] * scale
    return G


def characteristic_roots(A1: np.ndarray, A2: np.ndarray, tau: float, M: int = 16) -> np.ndarray:
    """Approximate characteristic roots (d + r M,) of xi' = A1 xi + A2 xi(t - tau), complex; r = rank A2.

    The generator's discretisation on the M + 1 Chebyshev nodes of [-tau, 0] (nodes theta = tau
    (x - 1) / 2): the equation at theta_0 = 0, the interpolant's derivative at the others, for the
    coordinates that enter the delayed term (:func:`_generators`). The rightmost roots converge
    spectrally in M. tau = 0 gives eig(A1 + A2).
    """
    A1 = np.atleast_2d(np.asarray(A1, float))
    A2 = np.atleast_2d(np.asarray(A2, float))
    if tau < 0:
        raise ValueError(f"tau: expected >= 0, got {tau}")
    if tau == 0:
        return np.linalg.eigvals(A1 + A2)
    return np.linalg.eigvals(_generators(A1[None], A2[None], np.array([float(tau)]), M)[0])


def spectral_abscissa(A1, A2, tau: float, M: int = 16) -> float:
    """max Re of the characteristic roots (the frozen-parameter stability margin; < 0 is stable)."""
    return float(np.max(characteristic_roots(A1, A2, tau, M).real))


def spectral_abscissa_many(A1: np.ndarray, A2: np.ndarray, taus: np.ndarray, M: int = 16) -> np.ndarray:
    """spectral_abscissa for a batch: A1, A2 (B, d, d), taus (B,) >= 0 -> (B,).

    The same discretised generator as :func:`characteristic_roots` (its delayed coordinates: the
    row space of all the A2 together), stacked and handed to one batched ``np.linalg.eigvals``
    call (no Python loop per loop; tau = 0 rows use eig(A1 + A2))."""
    A1 = np.asarray(A1, float)
    A2 = np.asarray(A2, float)
    taus = np.asarray(taus, float).reshape(-1)
    B, d = A1.shape[0], A1.shape[1]
    if A1.shape != (B, d, d) or A2.shape != (B, d, d) or taus.shape != (B,):
        raise ValueError(f"spectral_abscissa_many: expected A1, A2 (B, d, d) and taus (B,), got "
                         f"{A1.shape}, {A2.shape}, {taus.shape}")
    if np.any(taus < 0):
        raise ValueError(f"taus: expected >= 0, got min {taus.min()}")
    out = np.empty(B)
    zero = taus == 0
    if zero.any():
        out[zero] = np.linalg.eigvals(A1[zero] + A2[zero]).real.max(axis=1)
    pos = ~zero
    if pos.any():
        out[pos] = np.linalg.eigvals(_generators(A1[pos], A2[pos], taus[pos], M)).real.max(axis=1)
    return out


def _sigma_max(cl: ClosedLoop, tau: float, w: np.ndarray) -> np.ndarray:
    """sigma_max(G(j w)) for frequencies w (F,)."""
    e = np.exp(-1j * w * tau)[:, None, None]
    K = 1j * w[:, None, None] * np.eye(cl.d) - cl.A1 - cl.A2 * e
    H = (cl.C1 + cl.C2 * e) @ np.linalg.solve(K, np.broadcast_to(cl.B, (len(w), *cl.B.shape))) + cl.D
    return np.linalg.svd(H, compute_uv=False)[:, 0]


def _sigma_max_rows(mats: tuple[np.ndarray, ...], tau: np.ndarray, w: np.ndarray) -> np.ndarray:
    """sigma_max(G_k(j w_k)) for rows k: mats = (A1, A2, B, C1, C2, D) each stacked (M, ., .),
    tau and w (M,): one frequency per row, each row its own loop (the batched refinement)."""
    A1, A2, B, C1, C2, D = mats
    e = np.exp(-1j * w * tau)[:, None, None]
    K = 1j * w[:, None, None] * np.eye(A1.shape[1]) - A1 - A2 * e
    H = (C1 + C2 * e) @ np.linalg.solve(K, B.astype(complex)) + D
    return np.linalg.svd(H, compute_uv=False)[:, 0]


#: the golden ratio's conjugate, (sqrt 5 - 1) / 2: the interval shrink of one golden-section step
_GOLD = (np.sqrt(5.0) - 1.0) / 2.0


def _golden_max_rows(mats, tau, lo, hi, xatol) -> tuple[np.ndarray, np.ndarray]:
    """(max f, argmax) of f_k(x) = sigma_max(G_k(j x)) on [lo_k, hi_k] for every row k at once by
    golden-section search, each row to its own absolute tolerance xatol_k (a local maximum of a
    unimodal bracket, as scipy's bounded Brent finds it, one batched evaluation per step)."""
    a, b = lo.astype(float).copy(), hi.astype(float).copy()
    x1, x2 = b - _GOLD * (b - a), a + _GOLD * (b - a)
    f1, f2 = _sigma_max_rows(mats, tau, x1), _sigma_max_rows(mats, tau, x2)
    width = np.max((b - a) / xatol)
    steps = int(np.ceil(np.log(max(width, 1.0)) / -np.log(_GOLD))) + 1
    for _ in range(steps):
        left = f1 > f2  # the maximum lies in [a, x2]: drop (x2, b]
        b = np.where(left, x2, b)
        a = np.where(left, a, x1)
        keep_x, keep_f = np.where(left, x1, x2), np.where(left, f1, f2)
        new_x = np.where(left, b - _GOLD * (b - a), a + _GOLD * (b - a))
        new_f = _sigma_max_rows(mats, tau, new_x)
        x1, f1 = np.where(left, new_x, keep_x), np.where(left, new_f, keep_f)
        x2, f2 = np.where(left, keep_x, new_x), np.where(left, keep_f, new_f)
    top = f1 >= f2
    return np.where(top, f1, f2), np.where(top, x1, x2)


def hinf_sweep(cl: ClosedLoop, tau: float, omegas: np.ndarray | None = None, *, refine: bool = True,
               n_peaks: int = 3, xtol: float = 1e-10) -> tuple[float, float]:
    """Peak of sigma_max(G(jw)) over frequency, and the frequency where it occurs.

    omegas: (F,) rad/s; default 600 log-spaced points in [1e-3, 1e3] plus 0. With ``refine``,
    the ``n_peaks`` highest local maxima of the sweep are each refined by a golden-section search
    between their neighbouring grid frequencies (to ``xtol`` relative), so a resonance narrower
    than the grid spacing is not under-read; the result is never below the sweep's own maximum.
    Only meaningful for a stable loop (check the spectral abscissa first). One loop of
    :func:`hinf_sweep_many`.
    """
    peaks, ws = hinf_sweep_many([cl], [tau], omegas, refine=refine, n_peaks=n_peaks, xtol=xtol)
    return float(peaks[0]), float(ws[0])


def hinf_sweep_many(cls, taus, omegas: np.ndarray | None = None, *, refine: bool = True, n_peaks: int = 3,
                    xtol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """:func:`hinf_sweep` for a batch of loops: (peaks (B,), frequencies (B,)).

    Each loop's sweep is one batched call over the frequencies; the refinements of every loop's
    candidate peaks run together, one batched evaluation per golden-section step (the frozen
    checks refine ~3000 brackets: one scalar search each cost 0.6 ms per evaluation)."""
    if omegas is None:
        omegas = np.concatenate([[0.0], np.logspace(-3, 3, 600)])
    w = np.asarray(omegas, float)
    order = np.argsort(w)
    ws = w[order]
    cls = list(cls)
    taus = np.asarray(taus, float).reshape(-1)
    if len(taus) != len(cls):
        raise ValueError(f"hinf_sweep_many: expected one tau per loop, got {len(taus)} for {len(cls)} loops")
    peaks, wpk = np.zeros(len(cls)), np.zeros(len(cls))
    rows: list[tuple[int, float, float, float]] = []  # (loop, lo, hi, xatol) brackets to refine
    for j, (cl, tau) in enumerate(zip(cls, taus)):
        if cl.B.shape[1] == 0 or cl.C1.shape[0] == 0:
            continue
        sv = _sigma_max(cl, tau, w)
        k = int(np.argmax(sv))
        peaks[j], wpk[j] = sv[k], w[k]
        if not refine or len(w) < 3:
            continue
        ss = sv[order]
        interior = np.flatnonzero((ss[1:-1] >= ss[:-2]) & (ss[1:-1] >= ss[2:])) + 1
        cand = list(interior[np.argsort(ss[interior])[::-1][:n_peaks]])
        if ss[-1] > ss[-2]:
            cand.append(len(ss) - 1)  # rising at the top end: search the last interval
        for i in cand:
            lo, hi = ws[max(i - 1, 0)], ws[min(i + 1, len(ws) - 1)]
            if hi > lo:
                rows.append((j, lo, hi, xtol * max(1.0, abs(ws[i]))))
    if rows:
        idx = np.array([r[0] for r in rows])
        lo, hi, tol = (np.array([r[c] for r in rows]) for c in (1, 2, 3))
        # rows grouped by the loops' shapes (one stack per shape; the frozen checks have one)
        shape_of = [tuple(m.shape for m in (cls[j].A1, cls[j].B, cls[j].C1)) for j in idx]
        for shp in dict.fromkeys(shape_of):
            sel = np.array([s == shp for s in shape_of])
            sub = idx[sel]
            mats = tuple(np.stack([getattr(cls[j], a) for j in sub]) for a in ("A1", "A2", "B", "C1", "C2", "D"))
            f, x = _golden_max_rows(mats, taus[sub], lo[sel], hi[sel], tol[sel])
            for j, fj, xj in zip(sub, f, x):
                if fj > peaks[j]:
                    peaks[j], wpk[j] = fj, xj
    return peaks, wpk
