"""Fitting LPV models to rigid bodies, the engine floor's numerical helpers (MATH §7): finite
differences, zero-order-hold integrals, the fidelity input sequence and error norms. The robots'
fidelity rigs (``Robot.fidelity_report``) are built from these; :mod:`sim.fidelity` is the
entry point that runs them.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["rel", "max_entry_rel", "central_jacobian", "zoh_integral", "input_sequence", "lpv_zoh_sim"]


def rel(a: np.ndarray, b: np.ndarray) -> float:
    """Relative error ||a - b||_F / ||b||_F."""
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def max_entry_rel(a: np.ndarray, b: np.ndarray) -> float:
    """max_ij |a_ij - b_ij| / max(|b_ij|, 1e-3 max|b|): entry-wise, small entries floored."""
    floor = 1e-3 * float(np.max(np.abs(b)))
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), floor)))


def central_jacobian(f, x0: np.ndarray, eps: float) -> np.ndarray:
    """d f / d x at x0 by central differences: f (n,) -> (m,), returns (m, n)."""
    cols = []
    for k in range(x0.size):
        d = np.zeros_like(x0, dtype=float)
        d[k] = eps
        cols.append((f(x0 + d) - f(x0 - d)) / (2 * eps))
    return np.stack(cols, axis=1)


def zoh_integral(A: np.ndarray, h: float) -> np.ndarray:
    """int_0^h expm(A s) ds, via the augmented matrix exponential."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A * h
    M[:n, n:] = np.eye(n) * h
    return scipy.linalg.expm(M)[:n, n:]


def input_sequence(t: np.ndarray, nu: int) -> np.ndarray:
    """A fixed, smooth, multi-sine input shape (T, nu) with peak 1 per channel."""
    base = np.stack([np.sin(0.9 * t + 0.5 * k) + 0.5 * np.sin(2.3 * t + k) for k in range(nu)], axis=1)
    return base / np.max(np.abs(base), axis=0, keepdims=True)


def lpv_zoh_sim(A: np.ndarray, B: np.ndarray, u: np.ndarray, h: float, x0=None) -> np.ndarray:
    """x' = A x + B u with u (T, nu) held over each step h: x (T + 1, n)."""
    n = A.shape[0]
    Ad = scipy.linalg.expm(A * h)
    Bd = zoh_integral(A, h) @ B
    x = np.zeros((u.shape[0] + 1, n))
    if x0 is not None:
        x[0] = x0
    for k in range(u.shape[0]):
        x[k + 1] = Ad @ x[k] + Bd @ u[k]
    return x
