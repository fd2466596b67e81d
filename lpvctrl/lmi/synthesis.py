"""The corrected synthesis LMI of Theorem 3.1 (MATH §4.3), built once as build -> solve -> recover.

Decision variables (MATH §4.3): constant X, Y (n x n sym), P~(rho) affine (2n sym), constant
Q~, R~ (2n sym), Aa^(rho), Ab^(rho) (n x n) and B^(rho) (n x ny) affine, constant Ca^, Cb^
(nu x n) and D^ (nu x ny), and gamma. The LMI L(rho, rho_dot, lam) < 0 is imposed on a set of
scheduling points (the box vertices, exact because L is multi-affine; or a grid), every rate
vertex, and lam in {lam_min, lam_max}.

Options (MATH §9, re-derived in :mod:`lpvctrl.lmi.analysis`):
- a parameter with ``rate = inf`` (MATH §9.2): P~ does not depend on it (no P~_j variable, no
  rho_dot_j term); the controller may still be scheduled on it (Aa^, Ab^, B^ stay affine in it).
  Correct: with P~_j = 0 every step of MATH §4.6 holds with P = Z^-T P~ Z^-1 independent of rho_j.
- ``delay_rate="any"`` (MATH §9.1): Q~ = 0, so Psi~22 = P~_dot - R~ and Psi~33 = -R~; the
  congruence of §4.6 maps it to Q = 0 in the analysis LMI, which covers any delay rate.
- ``delay_rate=d`` (float in [0, 1)): |tau_dot| <= d, imposed at tau_dot = d (the LMI is increasing
  in tau_dot because Q~ >= 0).
Either keeps L multi-affine in (rho, rho_dot, lam), so the vertices stay exact.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from lpvctrl.lmi.size import check_synthesis_size

from lpvctrl.model.plant import AssumptionError, Plant
from lpvctrl.options import GRAD, ControllerRho, DelayRate, Mode
from lpvctrl.lmi.affine import VarLayout, bblock, lmi_coefficients, lmi_constraint, tr
from lpvctrl.lmi.lmisolve import LMIProblem

if TYPE_CHECKING:  # cvxpy is imported where the cvxpy form of a problem is first asked for
    import cvxpy as cp

__all__ = ["SynthesisProblem", "SynthesisMismatch", "build_synthesis", "points_per_axis", "synthesis_points", "synthesis_layout", "lmi_matrix", "lmi_blocks_numeric"]


def points_per_axis(plant: Plant, mode: str, grid: int | None) -> int:
    """Scheduling points per parameter axis: 2 in vertex mode; in grid mode ``grid``, by default
    the paper's 50 points overall (ceil(50^(1/s)) per axis)."""
    mode = Mode.parse(mode)
    if mode == Mode.VERTEX:
        return 2
    return grid if grid is not None else int(np.ceil(50 ** (1.0 / plant.s)))  # Mode.GRID


def synthesis_points(plant: Plant, mode: str, grid: int | None) -> np.ndarray:
    """Scheduling points the LMIs are imposed on: (K, s). vertex mode: the 2^s corners."""
    k = points_per_axis(plant, mode, grid)
    # the size check before the grid is built: --grid 100000000 reached 10.5 GB building it
    vertex = Mode.parse(mode) == Mode.VERTEX
    check_synthesis_size(plant, 2 ** plant.s if vertex else k ** plant.s)
    return plant.box.vertices() if vertex else plant.box.grid(k)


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
    """The built problem over one decision vector: its LMIs as numbers (``lmis``: (f0, F, margin),
    ``f0 + sum_k x_k F_k <= -margin I``), the objective gamma as a coefficient row, the layout
    (names and shapes of the variables), the scheduling points, rate vertices, lam values and
    strictness eps. :meth:`direct` hands them to a solver as data (:class:`LMIProblem`);
    ``problem`` and ``x`` are the same problem in cvxpy, built on first use (cvxpy is imported
    only then)."""

    lmis: list
    gamma_row: tuple
    layout: VarLayout
    points: np.ndarray
    rate_vertices: np.ndarray
    lams: tuple[float, ...]
    eps: float
    plant: Plant
    n_lmis: int
    delay_rate: DelayRate = GRAD
    mismatch: tuple = ()
    _x: object = field(default=None, repr=False)
    _problem: object = field(default=None, repr=False)

    @property
    def x(self) -> "cp.Variable":
        if self._x is None:
            import cvxpy as cp

            self._x = cp.Variable(self.layout.size, name="x")
        return self._x

    @property
    def problem(self) -> "cp.Problem":
        """minimise gamma subject to every LMI and gamma >= 0, in cvxpy."""
        if self._problem is None:
            self._problem = self.direct().to_cvxpy(self.x, *self.gamma_row)
        return self._problem

    def linear_coefficients(self, fun) -> tuple[np.ndarray, float]:
        """(a, a0) of a scalar affine function of the variables (numpy, batched): a @ x + a0."""
        f0, F = lmi_coefficients(lambda v: np.asarray(fun(v)).reshape(-1, 1, 1), self.layout)
        return F[:, 0].toarray().ravel(), float(f0[0, 0])

    def linear(self, fun) -> "cp.Expression":
        """A scalar affine function of the variables (numpy, batched) as a cvxpy expression."""
        a, a0 = self.linear_coefficients(fun)
        return a @ self.x + a0

    def lmi(self, fun, margin: float = 0.0) -> tuple:
        """(f0, F, margin) of fun(v) <= -margin I, a symmetric affine matrix function of the variables."""
        f0, F = lmi_coefficients(fun, self.layout)
        return f0, F, margin

    def constraint(self, fun, margin: float = 0.0) -> "cp.Constraint":
        """fun(v) <= -margin I for a symmetric affine matrix function of the variables."""
        return lmi_constraint(self.x, *self.lmi(fun, margin))

    def direct(self, extra_lmis=(), extra_rows=()) -> LMIProblem:
        """Every LMI and gamma >= 0 as an :class:`LMIProblem`, with ``extra_lmis`` ((f0, F, margin))
        and ``extra_rows`` ((a, b): a^T x >= b) added."""
        lp = LMIProblem(self.layout.size)
        for f0, F, margin in (*self.lmis, *extra_lmis):
            lp.add_lmi(f0, F, margin)
        a, a0 = self.gamma_row
        lp.add_linear(a, -a0)
        for a, b in extra_rows:
            lp.add_linear(a, b)
        return lp

    def values(self, x: np.ndarray | None = None) -> dict:
        """The variables at ``x`` (default: the cvxpy variable's value after a cvxpy solve) by name
        (lists for the affine ones; P~ as a full stack, Q~ = 0 when delay_rate="any", see
        :func:`full_values`), gamma as a float."""
        v = full_values(self.plant, self.layout.unpack(self.x.value if x is None else x))
        v["gamma"] = float(np.asarray(v["gamma"]).reshape(()))
        return v


def synthesis_layout(plant: Plant, delay_rate="grad") -> VarLayout:
    """The decision vector: P~_j only for the parameters with a finite rate (MATH §9.2), Q~ only
    unless delay_rate="any" (MATH §9.1)."""
    n, nu, ny, s = plant.n, plant.nu, plant.ny, plant.s
    spec = [("X", (n, n), True), ("Y", (n, n), True)]
    spec += [(f"Pt[{j}]", (2 * n, 2 * n), True) for j in range(1 + int(np.sum(plant.box.bounded)))]
    spec += ([("Qt", (2 * n, 2 * n), True)] if DelayRate.parse(delay_rate).uses_Q else []) + [("Rt", (2 * n, 2 * n), True)]
    spec += [(f"Aa[{j}]", (n, n), False) for j in range(s + 1)]
    spec += [(f"Ab[{j}]", (n, n), False) for j in range(s + 1)]
    spec += [(f"Bh[{j}]", (n, ny), False) for j in range(s + 1)]
    spec += [("Cah", (nu, n), False), ("Cbh", (nu, n), False), ("Dh", (nu, ny), False), ("gamma", (), False)]
    return VarLayout(spec)


def full_values(plant: Plant, v: dict) -> dict:
    """Variable values with P~ as a full (s + 1) stack (zeros for rate = inf parameters) and Q~
    (zero when delay_rate="any"), so that every consumer can index P~ by parameter."""
    v = dict(v)
    Pt = list(v["Pt"])
    if len(Pt) != plant.s + 1:
        zero = 0 * Pt[0]
        it = iter(Pt[1:])
        Pt = [Pt[0]] + [next(it) if b else zero for b in plant.box.bounded]
    v["Pt"] = Pt
    if "Qt" not in v:
        v["Qt"] = 0 * v["Rt"]
    return v


def _affine(coeffs: list, rho: np.ndarray):
    out = coeffs[0]
    for j, r in enumerate(rho):
        if r != 0:
            out = out + float(r) * coeffs[1 + j]
    return out


def _blocks(plant: Plant, v: dict, rho: np.ndarray, lam: float):
    """The transformed blocks of MATH §4.2 (A1, A2, B, C1, C2, D of the LMI) at (rho, lam)."""
    n = plant.n
    md = plant.modal(rho, lam)
    A, Ab2 = plant.part("A_a1", rho), plant.part("A_b2", rho)
    B2, B1 = md["B2"], md["B1"]
    Cy, Dy = md["C21"], md["D21"]
    C1, C2, D11, D12 = md["C11"], md["C12"], md["D11"], md["D12"]
    X, Y = v["X"], v["Y"]
    Aa, Ab, Bh = _affine(v["Aa"], rho), _affine(v["Ab"], rho), _affine(v["Bh"], rho)
    Cah, Cbh, Dh = v["Cah"], v["Cbh"], v["Dh"]
    zX = 0 * X  # broadcasts constants to the batch
    del n
    A1 = bblock([[A @ Y + B2 @ Cah, A + B2 @ Dh @ Cy + zX], [Aa, X @ A + Bh @ Cy]])
    A2 = lam * bblock([[Ab2 @ Y + B2 @ Cbh, Ab2 + zX], [Ab, X @ Ab2]])
    Bc = bblock([[B1 + B2 @ Dh @ Dy + 0 * (X @ B1)], [X @ B1 + Bh @ Dy]])
    C1c = bblock([[C1 @ Y + D12 @ Cah, C1 + D12 @ Dh @ Cy]])
    C2c = bblock([[C2 @ Y + lam * (D12 @ Cbh), C2 + 0 * (D12 @ Dh @ Cy)]])
    Dc = D11 + D12 @ Dh @ Dy + 0 * X[..., :1, :1]
    return A1, A2, Bc, C1c, C2c, Dc


@dataclass(frozen=True)
class SynthesisMismatch:
    """A mismatch channel in the synthesis (MATH §9.3 made linear): parameter j, bound dbar, a
    FIXED S-procedure scalar eps (line-searched outside) and controller_rho ("own"/"common").

    Derivation (see :mod:`lpvctrl.lmi.analysis` for the analysis side). In the slack form (34)
    the mismatch input p enters the xi' equation, C gains a column L, and the congruence kappa
    maps V L to Z^T V L. own: L = I (2n), p -> S p with S = (Z^T V)^-1 so that Z^T V L S = I, and
    the multiplier D = V Z (eps I) Z^T V (a FULL-block multiplier, which the analysis allows;
    with MATH's scalar D = eps I this step is bilinear); q' = Z^T V q = [A1_j, A2_j, B_j] xi~,
    the rho_j-coefficients of the transformed blocks, linear in the hatted variables. common:
    only the plant rows move, L = [I; 0], Z^T V L = [I; X], and q = the plant rows'
    coefficients times Z = the top rows of [A1_j, A2_j, B_j], again linear. Both keep L
    multi-affine (vertices exact). The performance output must not depend on rho_j.
    """

    param: int
    dbar: float
    eps: float
    controller_rho: str = "own"


def lmi_matrix(plant: Plant, v: dict, rho: np.ndarray, rdot: np.ndarray, lam: float,
               delay_rate="grad", mismatch: tuple = ()) -> np.ndarray:
    """L(rho, rho_dot, lam) of MATH §4.3 from variable values v (batched (B, ...) or not);
    delay_rate as in :func:`build_synthesis` (with "any", Q~ = 0); mismatch: SynthesisMismatch
    channels (each adds a p and a q block, see its docstring)."""
    from lpvctrl.lmi.analysis import delay_rate_spec

    _, tdot_fn = delay_rate_spec(plant.delay, plant.box, delay_rate)
    v = full_values(plant, v)
    n, nw, nz = plant.n, plant.nw, plant.nz
    tb = plant.delay.tau_bar
    tdot = float(tdot_fn(rdot))
    I = np.eye(n)
    X, Y = v["X"], v["Y"]
    Pt = _affine(v["Pt"], rho)
    dPt = sum(float(rd) * v["Pt"][1 + j] for j, rd in enumerate(rdot)) + 0 * v["Pt"][0]
    Qt, Rt = v["Qt"], v["Rt"]
    g = v["gamma"]
    zX = 0 * X
    A1, A2, Bc, C1c, C2c, Dc = _blocks(plant, v, rho, lam)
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
    sizes = [n2, n2, n2, nw, nz, n2]
    for ch in mismatch:
        e = np.zeros(plant.s)
        e[ch.param] = 1.0
        hi = _blocks(plant, v, rho + e, lam)
        coef = [h - b for h, b in zip(hi, (A1, A2, Bc, C1c, C2c, Dc))]
        r = n2 if ch.controller_rho == ControllerRho.OWN else n
        inj = (np.eye(n2) + zX[..., :1, :1] if ch.controller_rho == ControllerRho.OWN
               else bblock([[I + zX], [X]]))
        qx, qt, qw = (c[..., :r, :] for c in coef[:3])
        k = len(sizes)
        for row in rows:
            row.extend([None, None])
        rows.append([None] * (k + 2))
        rows.append([None] * (k + 2))
        # p column: the injection in the zeta1, xi, xi_tau rows; -eps I on its diagonal
        for i in range(3):
            rows[i][k] = inj
        for i in range(3, k):
            rows[i][k] = Z(sizes[i], r)
        rows[k][k] = -ch.eps * np.eye(r)
        # q column: dbar eps q^T on (xi, xi_tau, w); -eps I on its diagonal
        rows[0][k + 1] = Z(n2, r)
        rows[1][k + 1] = ch.dbar * ch.eps * tr(qx)
        rows[2][k + 1] = ch.dbar * ch.eps * tr(qt)
        rows[3][k + 1] = ch.dbar * ch.eps * tr(qw)
        for i in range(4, k):
            rows[i][k + 1] = Z(sizes[i], r)
        rows[k][k + 1] = Z(r, r)
        rows[k + 1][k + 1] = -ch.eps * np.eye(r)
        sizes += [r, r]
    m = len(rows)
    for i in range(m):
        for j in range(i):
            rows[i][j] = tr(rows[j][i])
    return bblock(rows)


def check_mismatch_synthesis(plant: Plant, mismatch) -> None:
    """The performance output must not depend on a mismatched parameter (its coefficient would
    enter z, which the synthesis channel does not carry)."""
    for ch in mismatch:
        ControllerRho.parse(ch.controller_rho)  # OptionError naming controller_rho
        if not (ch.dbar >= 0 and ch.eps > 0):
            raise ValueError(f"mismatch: expected dbar >= 0 and eps > 0, got dbar {ch.dbar}, eps {ch.eps}")
        for key in ("C_a11", "C_b11", "C_a12", "C_b12", "D_a11", "D_b11"):
            if np.any(plant.parts[key][1 + ch.param]):
                raise AssumptionError(f"matrices.{key}: the synthesis mismatch channel needs z independent of "
                                      f"{plant.params[ch.param]!r}; got a {plant.params[ch.param]}-coefficient")


def build_synthesis(plant: Plant, mode: str = "vertex", grid: int | None = None, eps: float = 1e-6,
                    points: np.ndarray | None = None, delay_rate="grad", mismatch: tuple = ()) -> SynthesisProblem:
    """Build the synthesis SDP (minimise gamma) for ``plant``; nothing is solved here.

    delay_rate: "grad" (tau_dot = grad . rho_dot), "any" (Q~ = 0, MATH §9.1) or a bound d in
    [0, 1) on |tau_dot|. Parameters with rate = inf get no P~_j (MATH §9.2).
    Every LMI is turned into ``F0 + sum_k x_k F_k`` by one batched numpy evaluation.
    """
    delay_rate = DelayRate.parse(delay_rate)  # parsed once; a clear error for a bad option first
    delay_rate.tau_dot(plant.delay, plant.box)
    mode = Mode.parse(mode)
    mismatch = tuple(mismatch)
    check_mismatch_synthesis(plant, mismatch)
    plant.check_synthesis_assumptions()
    if mode == Mode.VERTEX:
        check_vertex_exactness(plant)
    pts = synthesis_points(plant, mode, grid) if points is None else np.atleast_2d(points)
    layout = synthesis_layout(plant, delay_rate)
    check_synthesis_size(plant, len(pts), layout.size)  # refuse before allocating what cannot fit (lmi/size.py)
    basis = layout.basis_chunks()
    lams = tuple(dict.fromkeys(plant.lam_range))
    rv = plant.box.rate_vertices()
    cons = []
    for rho in pts:
        for rd in rv:
            for lam in lams:
                f0, F = lmi_coefficients(lambda v: lmi_matrix(plant, v, rho, rd, lam, delay_rate, mismatch), layout, basis)
                cons.append((f0, F, eps))
    n_lmis = len(cons)
    for rho in plant.box.vertices():  # P~(rho) > 0 on the box: affine, so the vertices suffice
        f0, F = lmi_coefficients(lambda v: -_affine(full_values(plant, v)["Pt"], rho), layout, basis)
        cons.append((f0, F, eps))
    for name in (("Qt", "Rt") if delay_rate.uses_Q else ("Rt",)):
        f0, F = lmi_coefficients(lambda v: -v[name], layout, basis)
        cons.append((f0, F, eps))
    sp = SynthesisProblem(cons, (np.zeros(0), 0.0), layout, pts, rv, lams, eps, plant, n_lmis, delay_rate, mismatch)
    sp.gamma_row = sp.linear_coefficients(lambda v: v["gamma"])
    return sp


def lmi_blocks_numeric(plant: Plant, values: dict, rho, rdot, lam, delay_rate="grad", mismatch=()) -> np.ndarray:
    """L(rho, rho_dot, lam) evaluated with numpy at given variable values (for certificates)."""
    v = dict(values)
    v["gamma"] = np.asarray(values["gamma"], float).reshape(1, 1)
    return lmi_matrix(plant, v, np.asarray(rho, float), np.asarray(rdot, float), float(lam), delay_rate, mismatch)
