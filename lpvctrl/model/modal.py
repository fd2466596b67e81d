"""Modal closed loops of Theorem 2.1 (MATH §2): one per eigenvalue lam of the pattern matrices."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ClosedLoop", "closed_loop", "open_loop_delay_system"]


@dataclass(frozen=True)
class ClosedLoop:
    """xi' = A1 xi + A2 xi(t - tau) + B w,  z = C1 xi + C2 xi(t - tau) + D w.

    A1, A2: (d, d); B: (d, nw); C1, C2: (nz, d); D: (nz, nw). nw or nz may be 0.
    """

    A1: np.ndarray
    A2: np.ndarray
    B: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    D: np.ndarray

    @property
    def d(self) -> int:
        return self.A1.shape[0]


def closed_loop(plant, gains: dict, rho, lam: float) -> ClosedLoop:
    """The modal closed loop for eigenvalue lam at rho, general case under Assumption 3.1 (MATH §2).

    gains: the controller's six gains at rho (``ctrl.at(rho)``). xi = [x^_i; x^_k,i], d = 2n.
    """
    md = plant.modal(rho, lam)
    Ma, Mb, Ba, Ca, Cb, Da = (gains[k] for k in ("Ma", "Mb", "Ba", "Ca", "Cb", "Da"))
    B2, C21, C22, D21, D12 = md["B2"], md["C21"], md["C22"], md["D21"], md["D12"]
    A1 = np.block([[md["A1"] + B2 @ Da @ C21, B2 @ Ca], [Ba @ C21, Ma]])
    A2 = np.block([[md["A2"] + B2 @ Da @ C22, lam * B2 @ Cb], [Ba @ C22, lam * Mb]])
    B = np.vstack([md["B1"] + B2 @ Da @ D21, Ba @ D21])
    C1 = np.hstack([md["C11"] + D12 @ Da @ C21, D12 @ Ca])
    C2 = np.hstack([md["C12"] + D12 @ Da @ C22, lam * D12 @ Cb])
    D = md["D11"] + D12 @ Da @ D21
    return ClosedLoop(A1, A2, B, C1, C2, D)


def open_loop_delay_system(A: np.ndarray, Ad: np.ndarray, B: np.ndarray | None = None,
                           C: np.ndarray | None = None, Cd: np.ndarray | None = None,
                           D: np.ndarray | None = None) -> ClosedLoop:
    """A single delayed system x' = A x + Ad x(t - tau) + B w, z = C x + Cd x(t - tau) + D w (N = 1).

    Omitted B, C: no performance channel (stability analysis only)."""
    A = np.atleast_2d(np.asarray(A, float))
    Ad = np.atleast_2d(np.asarray(Ad, float))
    d = A.shape[0]
    B = np.zeros((d, 0)) if B is None else np.atleast_2d(np.asarray(B, float))
    nw = B.shape[1]
    if C is None:
        C = np.zeros((0, d))
    C = np.atleast_2d(np.asarray(C, float)).reshape(-1, d)
    nz = C.shape[0]
    Cd = np.zeros((nz, d)) if Cd is None else np.atleast_2d(np.asarray(Cd, float)).reshape(nz, d)
    D = np.zeros((nz, nw)) if D is None else np.atleast_2d(np.asarray(D, float)).reshape(nz, nw)
    return ClosedLoop(A, Ad, B, C, Cd, D)
