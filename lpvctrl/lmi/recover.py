"""Controller recovery from the synthesis variables (MATH §4.4, the paper's (17) corrected).

With constant X, Y and affine Aa^, Ab^, B^, every recovered gain is affine in rho, so the
coefficient stacks are mapped one coefficient at a time (the formulas are linear in them).
"""

from __future__ import annotations

import numpy as np

from lpvctrl.model.controller import Controller
from lpvctrl.model.plant import Plant

__all__ = ["recover_controller", "factor_NM"]


def factor_NM(X: np.ndarray, Y: np.ndarray, method: str = "svd") -> tuple[np.ndarray, np.ndarray]:
    """Factor N M^T = I - X Y. "identity": N = I, M^T = I - XY. "svd": balanced split
    N = U sqrt(S), M^T = sqrt(S) V^T of I - XY = U S V^T (better conditioned). Returns (N, MT)."""
    n = X.shape[0]
    T = np.eye(n) - X @ Y
    if method == "identity":
        return np.eye(n), T
    if method == "svd":
        U, S, Vt = np.linalg.svd(T)
        r = np.sqrt(S)
        return U * r[None, :], r[:, None] * Vt
    raise ValueError(f"factorization: expected 'svd' or 'identity', got {method!r}")


def recover_controller(plant: Plant, values: dict, *, factorization: str = "svd", info: dict | None = None,
                       gamma: float | None = None) -> Controller:
    """Gains Ma, Mb, Ba (affine), Ca, Cb, Da (constant) from solved variable values.

    values: "X", "Y" (n, n); "Aa", "Ab" lists of (n, n); "Bh" list of (n, ny); "Cah", "Cbh"
    (nu, n); "Dh" (nu, ny) -- the numeric values of the synthesis variables.
    """
    X, Y = values["X"], values["Y"]
    N, MT = factor_NM(X, Y, factorization)
    Ni = np.linalg.inv(N)
    MTi = np.linalg.inv(MT)
    s = plant.s
    Cy = plant.parts["C_a21"][0]
    A_c = plant.parts["A_a1"]
    Ab_c = plant.parts["A_b2"]
    B2_c = plant.parts["B_a2"]
    Da = values["Dh"]
    Ca = (values["Cah"] - Da @ Cy @ Y) @ MTi
    Cb = values["Cbh"] @ MTi
    Ma, Mb, Ba = [], [], []
    for c in range(s + 1):
        Bac = Ni @ (values["Bh"][c] - X @ B2_c[c] @ Da)
        Ba.append(Bac)
        Ma.append(Ni @ (values["Aa"][c] - X @ (A_c[c] + B2_c[c] @ Da @ Cy) @ Y - N @ Bac @ Cy @ Y
                        - X @ B2_c[c] @ Ca @ MT) @ MTi)
        Mb.append(Ni @ (values["Ab"][c] - X @ Ab_c[c] @ Y - X @ B2_c[c] @ Cb @ MT) @ MTi)
    zeros = lambda G: np.concatenate([G[None], np.zeros((s, *G.shape))])  # noqa: E731
    return Controller(
        plant_name=plant.name, params=plant.params, lower=plant.box.lower, upper=plant.box.upper,
        gains={"Ma": np.array(Ma), "Mb": np.array(Mb), "Ba": np.array(Ba),
               "Ca": zeros(Ca), "Cb": zeros(Cb), "Da": zeros(Da)},
        gamma=gamma, info=info or {},
    )
