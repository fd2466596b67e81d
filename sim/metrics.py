"""One result vocabulary for the physics loop and lpvctrl's network simulator.

Both results are time first: t (T,), x (T, N, n), u (T, N, nu), sigma (T,), tau (T,) and rho per
agent (T, N, s) (the physics measures rho per agent; the network simulator's shared rho (T, s)
is broadcast by :func:`rho_per_agent`). The consensus metric below is the one both are judged by
(lpvctrl has no public consensus metric).
"""

from __future__ import annotations

import numpy as np

__all__ = ["consensus_error", "disagreement", "rho_per_agent"]


def consensus_error(x) -> np.ndarray:
    """sqrt(mean_i |x_i|^2) of states x (T, N, n): (T,). Every agent goes to x = 0 (lambda = 0
    is in every pattern's spectrum), so this is the distance from consensus."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 3:
        raise ValueError(f"x: expected states of shape (T, N, n), got {x.shape}")
    return np.sqrt(np.mean(np.sum(x ** 2, axis=2), axis=1))


def disagreement(x) -> np.ndarray:
    """sqrt(mean_i |x_i - mean_j x_j|^2) of states x (T, N, n): (T,)."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 3:
        raise ValueError(f"x: expected states of shape (T, N, n), got {x.shape}")
    dev = x - x.mean(axis=1, keepdims=True)
    return np.sqrt(np.mean(np.sum(dev ** 2, axis=2), axis=1))


def rho_per_agent(result) -> np.ndarray:
    """The result's scheduling parameters as (T, N, s): per-agent rho passes through, a shared
    rho (T, s) (network simulator) is repeated for each of the N agents of ``result.x``."""
    rho = np.asarray(result.rho, dtype=float)
    T, N = np.shape(result.x)[:2]
    if rho.ndim == 3:
        return rho
    if rho.ndim == 2 and rho.shape[0] == T:
        return np.broadcast_to(rho[:, None, :], (T, N, rho.shape[1]))
    raise ValueError(f"rho: expected (T, N, s) or (T, s) with T = {T}, got {rho.shape}")
