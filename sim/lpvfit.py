"""Fitting LPV models to rigid bodies, the engine floor's numerical helpers (MATH §7): finite
differences, zero-order-hold integrals, the fidelity input sequence and error norms. The robots'
fidelity rigs (``Robot.fidelity_report``) are built from these; :mod:`sim.fidelity` is the
entry point that runs them.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["rel", "max_entry_rel", "central_jacobian", "zoh_integral", "input_sequence", "lpv_zoh_sim",
           "lpv_period_map", "lpv_period_step", "model_error_gain"]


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


def lpv_period_map(plant, rho, h: float, lam: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(E_x (n, n), E_u (n, nu)): the LPV plant's exact map over h s at frozen rho with u held,
    w = 0, no neighbour term (lam = 0): x(h) = E_x x + E_u u (one matrix exponential)."""
    md = plant.modal(np.asarray(rho, float), lam)
    A, B = md["A1"], md["B2"]
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * h, B * h
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]


def lpv_period_step(plant, rho, x, u, h: float, lam: float = 0.0, period_map=None) -> np.ndarray:
    """The LPV plant's state after h s from x (n,) with u (nu,) held, w = 0, frozen rho, no
    neighbour term (lam = 0; exact: one matrix exponential). period_map: the
    :func:`lpv_period_map` of (plant, rho, h, lam) where the caller keeps it for many states."""
    Ex, Eu = lpv_period_map(plant, rho, h, lam) if period_map is None else period_map
    return Ex @ np.asarray(x, float) + Eu @ np.asarray(u, float)


def model_error_gain(samples, h: float) -> dict:
    """The model-error gain of a rig from one-period samples.

    samples: iterable of (x, u, x_rig, x_lpv, hidden): the LPV state x (n,) and input u (nu,) at
    the start of a control period of h s, the rig's state after it (the rigid body started in a
    state that reads x, u held by the robot's actuation) and the LPV plant's (u held, w = 0,
    :func:`lpv_period_step`); ``hidden`` (dict) the rigid-body state the LPV state does not fix.
    Samples with x = 0 and u = 0 (only the hidden state varied) give the residual

        beta = max |x_rig - x_lpv| / h                        (state units per second)

    and the others the gain

        eps = max (|x_rig - x_lpv| - beta h)+ / (h |(x, u)|)   (1/s),

    so that |x_rig - x_lpv| <= h (eps |(x, u)| + beta) on every sample: per unit time the rig
    departs from the model by at most eps |(x, u)| + beta, the size of a channel
    |p_i| <= eps |(x_i, u_i)| (``[design].model_error``, on the state) and an additive residual.
    It is a measurement over the samples, not a bound proven over the region."""
    rest, moved = [], []
    for x, u, xr, xl, hid in samples:
        q = np.concatenate([np.ravel(x), np.ravel(u)])
        err = float(np.linalg.norm(np.ravel(xr) - np.ravel(xl)))
        (moved if np.linalg.norm(q) > 0 else rest).append((q, err, np.ravel(xr) - np.ravel(xl), hid))
    if not moved:
        raise ValueError("samples: expected at least one sample with (x, u) != 0")
    beta = max((e for _, e, _, _ in rest), default=0.0) / h
    ratios = [max(e - beta * h, 0.0) / (h * float(np.linalg.norm(q))) for q, e, _, _ in moved]
    k = int(np.argmax(ratios))
    q, e, d, hid = moved[k]
    per_row = np.max(np.abs(np.array([dd for _, _, dd, _ in moved + rest])), axis=0) / h
    rest_row = (np.max(np.abs(np.array([dd for _, _, dd, _ in rest])), axis=0) / h if rest
                else np.zeros_like(per_row))
    return {"gain": float(ratios[k]), "residual": float(beta), "samples": len(moved), "rest_samples": len(rest),
            "period_s": float(h), "largest_rate_error_per_row": per_row.tolist(),
            "residual_per_row": rest_row.tolist(),
            "worst": {"x_u": q.tolist(), "error": d.tolist(), "hidden": hid}}
