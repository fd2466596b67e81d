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

    def to_control(self, tau: float, pade_order: int = 6, *, name: str = "modal loop"):
        """This frozen loop with its delay e^{-s tau} replaced by a Pade approximant of order
        ``pade_order`` (one per state channel), as a ``control.StateSpace``.

        States xi[0..d-1] then the delay states; inputs w[0..nw-1]; outputs z[0..nz-1]. With the
        Pade realisation (a, b, c, e) per channel, xi_tau ~ (I (x) c) x_d + e xi, so
            xi' = (A1 + e A2) xi + A2 (I (x) c) x_d + B w ,   x_d' = (I (x) a) x_d + (I (x) b) xi ,
            z   = (C1 + e C2) xi + C2 (I (x) c) x_d + D w .
        tau = 0 gives the delay-free loop (A1 + A2, ...). Needs the optional extra ``control``."""
        try:
            import control as ct
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("to_control needs python-control: pip install 'lpvctrl[control]' "
                              "(or pip install control==0.10.2)") from exc
        from scipy.signal import tf2ss

        if not (np.isfinite(tau) and tau >= 0):
            raise ValueError(f"tau: expected a finite delay >= 0, got {tau}")
        if int(pade_order) != pade_order or pade_order < 1:
            raise ValueError(f"pade_order: expected a positive integer, got {pade_order}")
        d, nw, nz = self.d, self.B.shape[1], self.C1.shape[0]
        if tau == 0:
            A, B, C, D = self.A1 + self.A2, self.B, self.C1 + self.C2, self.D
            states = [f"xi[{i}]" for i in range(d)]
        else:
            num, den = ct.pade(float(tau), int(pade_order))
            a, b, c, e = tf2ss(num, den)
            e = float(e[0, 0])
            eye = np.eye(d)
            Ad, Bd, Cd = np.kron(eye, a), np.kron(eye, b), np.kron(eye, c)
            m = Ad.shape[0]
            A = np.block([[self.A1 + e * self.A2, self.A2 @ Cd], [Bd, Ad]])
            B = np.vstack([self.B, np.zeros((m, nw))])
            C = np.hstack([self.C1 + e * self.C2, self.C2 @ Cd])
            D = self.D
            states = [f"xi[{i}]" for i in range(d)] + [f"pade[{i}]" for i in range(m)]
        return ct.ss(A, B, C, D, name=name, states=states, inputs=[f"w[{i}]" for i in range(nw)],
                     outputs=[f"z[{i}]" for i in range(nz)])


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
