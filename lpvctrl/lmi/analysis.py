"""The delay-dependent bounded-real lemma (MATH §3.3, the paper's (32)) for a fixed closed loop.

Decision variables: P(rho) = P0 + sum_j rho_j P_j (d x d sym), constant Q, R (d x d sym), gamma.
Theta(rho, rho_dot, lam) < 0 is imposed at every given scheduling point, every rate vertex and
every given lam (the ends of the eigenvalue interval suffice: Theta is affine in lam).
Feasibility certifies uniform asymptotic stability and ||z||_2 < gamma ||w||_2 for every
admissible rho(.) and tau(rho(.)) -- on the gridded points, which is the usual gridding caveat.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import cvxpy as cp
import numpy as np

from lpvctrl.lmi.size import check_analysis_size

from lpvctrl.model.modal import ClosedLoop
from lpvctrl.lmi.solvers import CERTIFY_SOLVER, Infeasible, SolveReport, solve
from lpvctrl.lmi.affine import VarLayout, bblock, lmi_coefficients, lmi_constraint, tr

__all__ = ["AnalysisResult", "analyze", "theta_blocks", "max_delay", "analyze_controller", "certificate_points"]


@dataclass
class AnalysisResult:
    """gamma: certified bound (nan for stability-only); P: list of (d, d) coefficient matrices;
    Q, R: (d, d); report: the solver's SolveReport; n_lmis: how many LMIs were imposed."""

    gamma: float
    P: list
    Q: np.ndarray
    R: np.ndarray
    report: SolveReport
    n_lmis: int
    points: np.ndarray


def theta_blocks(cl: ClosedLoop, P, dP, Q, R, gamma, tau_bar: float, tau_dot: float):
    """Theta of MATH §3.3 from numpy values of P, dP, Q, R (d, d) and gamma, batched (B, ...) or not."""
    d, nw, nz = cl.d, cl.B.shape[1], cl.C1.shape[0]
    A1, A2, B, C1, C2, D = cl.A1, cl.A2, cl.B, cl.C1, cl.C2, cl.D
    Z = np.zeros
    tb = tau_bar
    g = np.asarray(gamma, float)
    g = g.reshape(g.shape[:1] + (1, 1)) if g.ndim >= 1 else g
    rows = [
        [P @ A1 + A1.T @ P + dP + Q - R, P @ A2 + R, P @ B, C1.T, tb * (A1.T @ R)],
        [None, -(1.0 - tau_dot) * Q - R, Z((d, nw)), C2.T, tb * (A2.T @ R)],
        [None, None, -g * np.eye(nw), D.T, tb * (B.T @ R)],
        [None, None, None, -g * np.eye(nz), Z((nz, d))],
        [None, None, None, None, -R],
    ]
    for i in range(5):
        for j in range(i):
            rows[i][j] = tr(rows[j][i])
    keep = [i for i, size in enumerate((d, d, nw, nz, d)) if size > 0]
    return bblock([[rows[i][j] for j in keep] for i in keep])


def analyze(
    system: Callable[[np.ndarray, float], ClosedLoop],
    points: np.ndarray,
    rate_vertices: np.ndarray,
    lams: Sequence[float],
    tau_bar: float,
    tau_grad: np.ndarray | None = None,
    *,
    affine_P: bool = True,
    eps: float = 1e-7,
    solver: str = CERTIFY_SOLVER,
    progress: bool = False,
    label: str = "analysis",
) -> AnalysisResult:
    """Minimise gamma subject to Theta < 0 on points (K, s) x rate_vertices (R, s) x lams.

    system(rho, lam) -> ClosedLoop. tau_grad (s,): d tau / d rho (zero: constant delay).
    With no performance channel (nw = nz = 0) this is a stability test and gamma is nan
    (P >= I then normalises the homogeneous LMI so that eps has a scale).
    Raises Infeasible when no certificate exists for this grid.
    """
    points = np.atleast_2d(np.asarray(points, float))
    s = points.shape[1]
    rate_vertices = np.asarray(rate_vertices, float).reshape(-1, s) if s else np.zeros((1, 0))
    tau_grad = np.zeros(s) if tau_grad is None else np.asarray(tau_grad, float)
    systems = {(i, lam): system(rho, lam) for i, rho in enumerate(points) for lam in lams}
    cl0 = next(iter(systems.values()))
    d, nw, nz = cl0.d, cl0.B.shape[1], cl0.C1.shape[0]
    perf = nw > 0 and nz > 0
    nP = (s + 1) if affine_P else 1
    check_analysis_size(d, s, len(points), len(rate_vertices), len(lams), nw, nz, affine_P)  # lmi/size.py
    layout = VarLayout([(f"P[{j}]", (d, d), True) for j in range(nP)]
                       + [("Q", (d, d), True), ("R", (d, d), True), ("gamma", (), False)])
    basis = layout.basis_chunks()
    x = cp.Variable(layout.size, name="x")
    p_floor = eps if perf else 1.0
    cons = []

    def add(fun, margin):
        f0, F = lmi_coefficients(fun, layout, basis)
        cons.append(lmi_constraint(x, f0, F, margin))

    add(lambda v: -v["Q"], eps)
    add(lambda v: -v["R"], eps)
    n_lmis = 0
    for i, rho in enumerate(points):
        Pof = lambda v, rho=rho: v["P"][0] + sum(float(r) * v["P"][1 + j] for j, r in enumerate(rho) if affine_P)  # noqa: E731
        add(lambda v: -Pof(v), p_floor)
        for rd in rate_vertices:
            tdot = float(rd @ tau_grad) if s else 0.0
            dPof = lambda v, rd=rd: sum(float(q) * v["P"][1 + j] for j, q in enumerate(rd) if affine_P) + 0 * v["Q"]  # noqa: E731
            for lam in lams:
                cl = systems[(i, lam)]
                add(lambda v: theta_blocks(cl, Pof(v), dPof(v), v["Q"], v["R"], v["gamma"] if perf else 0.0,
                                           tau_bar, tdot), eps)
                n_lmis += 1
    e_gamma = np.zeros(layout.size)
    e_gamma[-1] = 1.0
    if perf:
        prob = cp.Problem(cp.Minimize(e_gamma @ x), cons + [e_gamma @ x >= 0])
    else:
        prob = cp.Problem(cp.Minimize(0), cons + [e_gamma @ x == 0])
    rep = solve(prob, solver, progress=progress, label=label)
    v = layout.unpack(x.value)
    return AnalysisResult(
        gamma=float(x.value[-1]) if perf else float("nan"),
        P=list(v["P"]), Q=v["Q"], R=v["R"], report=rep, n_lmis=n_lmis, points=points,
    )


def certificate_points(box, synthesis_points_per_axis: int | Sequence[int], factor: int = 4) -> np.ndarray:
    """A grid at least ``factor`` times finer than a synthesis grid with k points per axis."""
    ks = np.broadcast_to(np.asarray(synthesis_points_per_axis), (box.s,))
    return box.grid(tuple(int(factor * (k - 1) + 1) for k in ks))


def analyze_controller(plant, ctrl, points: np.ndarray, *, solver: str = CERTIFY_SOLVER, eps: float = 1e-7,
                       progress: bool = False) -> AnalysisResult:
    """The analysis LMI for a controller on ``plant`` at points (K, s), all rate vertices, lam at both ends."""
    from lpvctrl.model.modal import closed_loop

    ctrl.check_plant(plant)
    return analyze(
        lambda rho, lam: closed_loop(plant, ctrl.at(rho), rho, lam),
        points, plant.box.rate_vertices(), tuple(dict.fromkeys(plant.lam_range)),
        plant.delay.tau_bar, plant.delay.grad, eps=eps, solver=solver, progress=progress,
        label=f"analysis on {len(points)} points",
    )


def max_delay(A, Ad, *, lo: float = 0.0, hi: float = 10.0, tol: float = 1e-3,
              solver: str = CERTIFY_SOLVER, eps: float = 1e-6) -> float:
    """Largest constant delay tau for which x' = A x + Ad x(t - tau) is certified stable by the LMI.

    Bisection on tau_bar with tau constant (tau_dot = 0). A (d, d), Ad (d, d). Returns the
    largest certified value found (lo if even lo fails). The LMI is conservative: the true
    delay margin may be larger.
    """
    from lpvctrl.model.modal import open_loop_delay_system

    cl = open_loop_delay_system(A, Ad)

    def ok(tau: float) -> bool:
        try:
            res = analyze(lambda rho, lam: cl, np.zeros((1, 0)), np.zeros((1, 0)), (0.0,), tau, solver=solver, eps=eps)
        except Infeasible:
            return False
        return not res.report.inaccurate  # a feasibility claim must be accurate to count

    if not ok(lo):
        return lo
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo
