"""The corrected synthesis LMI of Theorem 3.1 (MATH §4.3), built once as build -> solve -> recover.

Decision variables (MATH §4.3): constant X, Y (n x n sym), P~(rho) affine (2n sym), constant
Q~, R~ (2n sym), Aa^(rho), Ab^(rho) (n x n) and B^(rho) (n x ny) affine, constant Ca^, Cb^
(nu x n) and D^ (nu x ny), and gamma. The LMI L(rho, rho_dot, lam) < 0 is imposed on a set of
scheduling points (the box vertices, exact because L is multi-affine; or a grid), every rate
vertex, and lam in {lam_min, lam_max}.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from lpvctrl.lmi.size import check_synthesis_size

from lpvctrl.model.plant import AssumptionError, Plant
from lpvctrl.lmi.affine import VarLayout, bblock, lmi_coefficients, lmi_constraint, tr

__all__ = ["SynthesisProblem", "build_synthesis", "points_per_axis", "synthesis_points", "synthesis_layout", "lmi_matrix", "lmi_blocks_numeric"]


def points_per_axis(plant: Plant, mode: str, grid: int | None) -> int:
    """Scheduling points per parameter axis: 2 in vertex mode; in grid mode ``grid``, by default
    the paper's 50 points overall (ceil(50^(1/s)) per axis)."""
    if mode == "vertex":
        return 2
    if mode == "grid":
        return grid if grid is not None else int(np.ceil(50 ** (1.0 / plant.s)))
    raise ValueError(f"mode: expected 'vertex' or 'grid', got {mode!r}")


def synthesis_points(plant: Plant, mode: str, grid: int | None) -> np.ndarray:
    """Scheduling points the LMIs are imposed on: (K, s). vertex mode: the 2^s corners."""
    k = points_per_axis(plant, mode, grid)
    return plant.box.vertices() if mode == "vertex" else plant.box.grid(k)


def check_vertex_exactness(plant: Plant) -> None:
    """Vertex mode is exact only when L is multi-affine; that needs Cy, Dy and D12 constant."""
    for key in ("C_a21", "D_a21", "D_a12"):
        if not plant.is_constant(key):
            raise AssumptionError(
                f"matrices.{key}: vertex mode needs it constant in rho (else the LMI is not multi-affine "
                f"and vertices do not cover the box); got a rho-dependent {key}. Use mode='grid'."
            )


@dataclass
class SynthesisProblem:
    """The built problem: the cvxpy Problem over one decision vector ``x``, its layout (names and
    shapes of the variables), the scheduling points, rate vertices, lam values and strictness eps."""

    problem: cp.Problem
    x: cp.Variable
    layout: VarLayout
    points: np.ndarray
    rate_vertices: np.ndarray
    lams: tuple[float, ...]
    eps: float
    plant: Plant
    n_lmis: int

    def linear(self, fun) -> cp.Expression:
        """A scalar affine function of the variables (numpy, batched) as a cvxpy expression."""
        f0, F = lmi_coefficients(lambda v: np.asarray(fun(v)).reshape(-1, 1, 1), self.layout)
        return F[:, 0].toarray().ravel() @ self.x + f0[0, 0]

    def constraint(self, fun, margin: float = 0.0) -> cp.Constraint:
        """fun(v) <= -margin I for a symmetric affine matrix function of the variables."""
        f0, F = lmi_coefficients(fun, self.layout)
        return lmi_constraint(self.x, f0, F, margin)

    def values(self) -> dict:
        """The solved variables by name (lists for the affine ones), gamma as a float."""
        v = self.layout.unpack(self.x.value)
        v["gamma"] = float(np.asarray(v["gamma"]).reshape(()))
        return v


def synthesis_layout(plant: Plant) -> VarLayout:
    n, nu, ny, s = plant.n, plant.nu, plant.ny, plant.s
    spec = [("X", (n, n), True), ("Y", (n, n), True)]
    spec += [(f"Pt[{j}]", (2 * n, 2 * n), True) for j in range(s + 1)]
    spec += [("Qt", (2 * n, 2 * n), True), ("Rt", (2 * n, 2 * n), True)]
    spec += [(f"Aa[{j}]", (n, n), False) for j in range(s + 1)]
    spec += [(f"Ab[{j}]", (n, n), False) for j in range(s + 1)]
    spec += [(f"Bh[{j}]", (n, ny), False) for j in range(s + 1)]
    spec += [("Cah", (nu, n), False), ("Cbh", (nu, n), False), ("Dh", (nu, ny), False), ("gamma", (), False)]
    return VarLayout(spec)


def _affine(coeffs: list, rho: np.ndarray):
    out = coeffs[0]
    for j, r in enumerate(rho):
        if r != 0:
            out = out + float(r) * coeffs[1 + j]
    return out


def lmi_matrix(plant: Plant, v: dict, rho: np.ndarray, rdot: np.ndarray, lam: float) -> np.ndarray:
    """L(rho, rho_dot, lam) of MATH §4.3 from variable values v (batched (B, ...) or not)."""
    n, nw, nz = plant.n, plant.nw, plant.nz
    md = plant.modal(rho, lam)
    A, Ab2 = plant.part("A_a1", rho), plant.part("A_b2", rho)
    B2, B1 = md["B2"], md["B1"]
    Cy, Dy = md["C21"], md["D21"]
    C1, C2, D11, D12 = md["C11"], md["C12"], md["D11"], md["D12"]
    tb = plant.delay.tau_bar
    tdot = float(plant.delay.tau_dot(rdot))
    I = np.eye(n)
    X, Y = v["X"], v["Y"]
    Pt = _affine(v["Pt"], rho)
    dPt = sum(float(rd) * v["Pt"][1 + j] for j, rd in enumerate(rdot)) + 0 * v["Pt"][0]
    Qt, Rt = v["Qt"], v["Rt"]
    Aa, Ab, Bh = _affine(v["Aa"], rho), _affine(v["Ab"], rho), _affine(v["Bh"], rho)
    Cah, Cbh, Dh = v["Cah"], v["Cbh"], v["Dh"]
    g = v["gamma"]
    zX = 0 * X  # broadcasts constants to the batch

    A1 = bblock([[A @ Y + B2 @ Cah, A + B2 @ Dh @ Cy + zX], [Aa, X @ A + Bh @ Cy]])
    A2 = lam * bblock([[Ab2 @ Y + B2 @ Cbh, Ab2 + zX], [Ab, X @ Ab2]])
    Bc = bblock([[B1 + B2 @ Dh @ Dy], [X @ B1 + Bh @ Dy]])
    C1c = bblock([[C1 @ Y + D12 @ Cah, C1 + D12 @ Dh @ Cy]])
    C2c = bblock([[C2 @ Y + lam * (D12 @ Cbh), C2 + 0 * (D12 @ Dh @ Cy)]])
    Dc = D11 + D12 @ Dh @ Dy
    Vt = bblock([[Y, I + zX], [I + zX, X]])
    n2 = 2 * n
    Z = lambda r, c: np.zeros((r, c))  # noqa: E731
    rows = [
        [-2 * Vt, Pt - Vt + A1, -Vt + A2, Bc, Z(n2, nz), Vt + tb * Rt],
        [None, dPt + Qt - Rt + A1 + tr(A1), Rt + tr(A1) + A2, Bc, tr(C1c), Vt - Pt],
        [None, None, -(1.0 - tdot) * Qt - Rt + A2 + tr(A2), Bc, tr(C2c), Vt],
        [None, None, None, -g * np.eye(nw), tr(Dc), Z(nw, n2)],
        [None, None, None, None, -g * np.eye(nz), Z(nz, n2)],
        [None, None, None, None, None, -(1 + 2 * tb) * Rt],
    ]
    for i in range(6):
        for j in range(i):
            rows[i][j] = tr(rows[j][i])
    return bblock(rows)


def build_synthesis(plant: Plant, mode: str = "vertex", grid: int | None = None, eps: float = 1e-6,
                    points: np.ndarray | None = None) -> SynthesisProblem:
    """Build the synthesis SDP (minimise gamma) for ``plant``; nothing is solved here.

    Every LMI is turned into ``F0 + sum_k x_k F_k`` by one batched numpy evaluation.
    """
    plant.check_synthesis_assumptions()
    if mode == "vertex":
        check_vertex_exactness(plant)
    pts = synthesis_points(plant, mode, grid) if points is None else np.atleast_2d(points)
    check_synthesis_size(plant, len(pts))  # refuse before allocating what cannot fit (lmi/size.py)
    layout = synthesis_layout(plant)
    x = cp.Variable(layout.size, name="x")
    basis = layout.basis_chunks()
    lams = tuple(dict.fromkeys(plant.lam_range))
    rv = plant.box.rate_vertices()
    cons = []
    for rho in pts:
        for rd in rv:
            for lam in lams:
                f0, F = lmi_coefficients(lambda v: lmi_matrix(plant, v, rho, rd, lam), layout, basis)
                cons.append(lmi_constraint(x, f0, F, eps))
    n_lmis = len(cons)
    for rho in plant.box.vertices():  # P~(rho) > 0 on the box: affine, so the vertices suffice
        f0, F = lmi_coefficients(lambda v: -_affine(v["Pt"], rho), layout, basis)
        cons.append(lmi_constraint(x, f0, F, eps))
    for name in ("Qt", "Rt"):
        f0, F = lmi_coefficients(lambda v: -v[name], layout, basis)
        cons.append(lmi_constraint(x, f0, F, eps))
    sp = SynthesisProblem(None, x, layout, pts, rv, lams, eps, plant, n_lmis)
    gamma = sp.linear(lambda v: v["gamma"])
    sp.problem = cp.Problem(cp.Minimize(gamma), cons + [gamma >= 0])
    return sp


def lmi_blocks_numeric(plant: Plant, values: dict, rho, rdot, lam) -> np.ndarray:
    """L(rho, rho_dot, lam) evaluated with numpy at given variable values (for certificates)."""
    v = dict(values)
    v["gamma"] = np.asarray(values["gamma"], float).reshape(1, 1)
    return lmi_matrix(plant, v, np.asarray(rho, float), np.asarray(rdot, float), float(lam))
