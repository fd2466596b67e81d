"""A whole-box form of the analysis LMI (MATH §3.3) for a fixed controller, and for a fixed multiplier.

The whole-box form. The bound of MATH §3.2 on V' + |z|^2/gamma - gamma |w|^2 is a quadratic form
in nu = [eta; xi; xi_tau; w] (eta = xi', sizes d, d, d, nw) restricted to the subspace
H nu = 0, H = [-I, A1, A2, B] (the closed-loop equation):

    Omega = [[tbar^2 R,  P,             0,                  0        ],
             [P,         dP + Q - R,    R,                  0        ],
             [0,         R,             -(1 - tau_dot) Q - R, 0      ],
             [0,         0,             0,                  -gamma I ]]  plus  C^T C / gamma,  C = [0, C1, C2, D].

(Expanding the Jensen bound -(xi - xi_tau)^T R (xi - xi_tau) gives the R blocks; with eta
eliminated this is exactly Theta of MATH §3.3.) Finsler's lemma with a multiplier G
((3d + nw) x d) and a Schur complement on the z channel give the sufficient LMI

    W(rho, rho_dot, lam) = [[Omega + He(G H), C^T], [C, -gamma I]]  < 0 .

With G constant, P(rho) affine, Q, R constant and the closed loop affine in rho (plant affine,
Ma, Mb, Ba affine, Ca, Cb, Da constant), W is multi-affine in (rho, rho_dot, lam): imposed at
the vertices of the box x rate box x [lam_min, lam_max] it holds on the whole box (the argument
of MATH §4.3), so the certified gamma has no gridding caveat. (At one frozen point a free G makes
W < 0 equivalent to Theta < 0; a constant G is the only restriction, and the price of the box.)

W is affine in (P, Q, R, G, gamma) for a fixed controller (:func:`analyze_whole_box`) and in
(controller, P, Q, R, gamma) for a fixed G: the V-K iteration (lpvctrl.synth.vk) alternates them.
Where the closed loop is not affine in rho (a plant or gain that is not), :func:`check_multi_affine`
refuses: the vertices would not cover the box.

:func:`lifted_wirtinger_lmi` is the same construction for the augmented Wirtinger functional of
:func:`lpvctrl.lmi.analysis.theta_wirtinger` (``functional="wirtinger"`` here and in the V-K
iteration): still multi-affine, still affine in the controller for a fixed G.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from lpvctrl.lmi.analysis import (WIRTINGER_KEYS, _gamma_batch, check_functional, wirtinger_form, wirtinger_pa,
                                  wirtinger_rc, wirtinger_spec)
from lpvctrl.model.controller import GAIN_KEYS, Controller
from lpvctrl.options import Functional

__all__ = ["WholeBoxAnalysis", "lifted_lmi", "lifted_wirtinger_lmi", "analyze_whole_box", "check_multi_affine",
           "LiftedBuilder", "numeric_worst", "lkf_spec", "affine_eval", "AFFINE_GAINS", "gain_spec", "gains_from"]

#: the controller blocks that are affine in rho; Ca, Cb, Da stay constant (MATH §4.3)
AFFINE_GAINS = ("Ma", "Mb", "Ba")


def gain_spec(plant) -> list:
    """The VarLayout spec of the controller's gains as decision variables (V-K controller steps):
    ``K<key>[j]``, s + 1 coefficients for the affine blocks, one for the constant ones."""
    n, nu, ny, s = plant.n, plant.nu, plant.ny, plant.s
    shapes = {"Ma": (n, n), "Mb": (n, n), "Ba": (n, ny), "Ca": (nu, n), "Cb": (nu, n), "Da": (nu, ny)}
    return [(f"K{k}[{j}]", shapes[k], False) for k in GAIN_KEYS for j in range(s + 1 if k in AFFINE_GAINS else 1)]


def gains_from(v, plant) -> dict:
    """The gains of an unpacked :func:`gain_spec` layout as GAIN_KEYS -> s + 1 coefficients (the
    constant blocks padded with zeros)."""
    out = {}
    for k in GAIN_KEYS:
        lst = list(v[f"K{k}"])
        if k not in AFFINE_GAINS:
            lst = lst + [0 * lst[0]] * plant.s
        out[k] = lst
    return out


def affine_eval(coefs, rho):
    """coefs: list of (..., p, q) arrays (s + 1 of them), rho (s,) -> coefs[0] + sum_j rho_j coefs[1 + j]."""
    out = coefs[0]
    for r, c in zip(rho, coefs[1:]):
        out = out + float(r) * c
    return out


def _bmat(rows):
    from lpvctrl.lmi.affine import bblock

    return bblock(rows)


def _closed_loop_blocks(md: dict, g: dict, lam: float):
    """Closed-loop blocks of MATH §2 for possibly batched gains g (each (p, q) or (B, p, q))."""
    B2, C21, C22, D21, D12 = md["B2"], md["C21"], md["C22"], md["D21"], md["D12"]
    Ma, Mb, Ba, Ca, Cb, Da = (g[k] for k in GAIN_KEYS)
    A1 = _bmat([[md["A1"] + B2 @ Da @ C21, B2 @ Ca], [Ba @ C21, Ma]])
    A2 = _bmat([[md["A2"] + B2 @ Da @ C22, lam * (B2 @ Cb)], [Ba @ C22, lam * Mb]])
    B = _bmat([[md["B1"] + B2 @ Da @ D21], [Ba @ D21]])
    C1 = _bmat([[md["C11"] + D12 @ Da @ C21, D12 @ Ca]])
    C2 = _bmat([[md["C12"] + D12 @ Da @ C22, lam * (D12 @ Cb)]])
    D = md["D11"] + D12 @ Da @ D21
    return A1, A2, B, C1, C2, D


def lifted_lmi(plant, rho, rho_dot, lam, gains: dict, P: list, Q, R, G, gamma):
    """W(rho, rho_dot, lam) of the module docstring, (3d + nw + nz) square.

    gains: GAIN_KEYS -> list of s + 1 coefficient arrays; P: s + 1 coefficient matrices (d, d);
    Q, R (d, d); G (3d + nw, d); gamma scalar or (B, 1, 1). Any of them may carry a leading
    batch axis (that is how the LMI's coefficients are extracted)."""
    from lpvctrl.lmi.affine import tr

    (A1, A2, B, C1, C2, D), Pr, dP = _vertex_data(plant, rho, rho_dot, lam, gains, P)
    d, nw, nz = plant.n * 2, plant.nw, plant.nz
    tb = float(plant.delay.tau_bar)
    tdot = float(plant.delay.tau_dot(rho_dot))
    I = np.eye(d)
    Z = np.zeros
    H = _bmat([[-I + 0 * A1, A1, A2, B]])  # (d, 3d + nw), batched when the controller is
    GH = G @ H
    He = GH + tr(GH)
    zg = 0 * Q
    Om = _bmat([[tb ** 2 * R, Pr, zg, Z((d, nw))],
                [Pr, dP + Q - R, R, Z((d, nw))],
                [zg, R, -(1.0 - tdot) * Q - R, Z((d, nw))],
                [Z((nw, d)), Z((nw, d)), Z((nw, d)), -np.asarray(gamma) * np.eye(nw)]])
    Cz = _bmat([[Z((nz, d)) + 0 * C1[..., :, :d], C1, C2, D]])
    return _bmat([[Om + He, tr(Cz)], [Cz, -np.asarray(gamma) * np.eye(nz)]])


def lifted_wirtinger_lmi(plant, rho, rho_dot, lam, gains: dict, P: list, Q, R, W: dict, G, gamma):
    """The lifted form of the Wirtinger LMI (lpvctrl.lmi.analysis.theta_wirtinger), (6d + nw + nz) square.

    The same bound on V' + |z|^2/gamma - gamma |w|^2, written as a quadratic form Omega in
    nu = [xi'; xi; xi_tau; xi_h; nu1; nu2; w] (xi' a coordinate: zeta' = [xi'; xi - (1 - tau_dot)
    xi_tau; (1 - tau_dot) xi_tau - xi_h], and h^2 xi'^T R xi' a block), restricted to
    H nu = 0, H = [-I, A1, A2, 0, 0, 0, B] by Finsler's lemma with a constant multiplier G
    ((6d + nw) x d), z by a Schur complement:

        [[Omega + He(G H), Cz^T], [Cz, -gamma I]] < 0,  Cz = [0, C1, C2, 0, 0, 0, D].

    Omega is multi-affine in (rho, rho_dot): P(rho) and tau(rho) are affine and never multiply
    each other or the closed loop, and the only product of two of them, tau(rho) tau_dot(rho_dot),
    is affine in each coordinate. H and Cz are affine in rho (an affine closed loop). So the
    vertices of box x rate box x [lam_min, lam_max] cover the whole box with no curvature
    condition, and with G fixed the LMI is affine in (controller, LKF, gamma): the V-K controller
    step. W: Q2, P12, P13, P23, P22, P33 (d, d) and S (2d, 2d); Q: Q1. Batched arguments allowed."""
    from lpvctrl.lmi.affine import tr

    (A1, A2, B, C1, C2, D), Pr, dP = _vertex_data(plant, rho, rho_dot, lam, gains, P)
    d, nw, nz = plant.n * 2, plant.nw, plant.nz
    h = float(plant.delay.tau_bar)
    N = 6 * d + nw
    eye = np.eye(N)
    Ed, Ex, Et, Eh, E1, E2 = (eye[k * d:(k + 1) * d] for k in range(6))
    Ew = eye[6 * d:]
    gam = _gamma_batch(gamma)
    Om = wirtinger_form(wirtinger_pa(Pr, W), dP, Q, W["Q2"], R, W["S"], gam, float(plant.delay.tau(rho)), h,
                        float(plant.delay.tau_dot(rho_dot)), Ed, (Ex, Et, Eh, E1, E2, Ew)) + h * h * (Ed.T @ R @ Ed)
    H = -Ed + A1 @ Ex + A2 @ Et + B @ Ew
    GH = G @ H
    Cz = C1 @ Ex + C2 @ Et + D @ Ew
    return _bmat([[Om + GH + tr(GH), tr(Cz)], [Cz, -gam * np.eye(nz)]])


def _vertex_data(plant, rho, rho_dot, lam, gains: dict, P: list):
    """The closed-loop blocks (A1, A2, B, C1, C2, D) at (rho, lam) for the (possibly batched)
    gains, P(rho) and P_dot(rho_dot): what both lifted LMIs start from."""
    md = plant.modal(rho, lam)
    g = {k: affine_eval(gains[k], rho) for k in GAIN_KEYS}
    Pr = affine_eval(P, rho)
    dP = sum(float(q) * Pj for q, Pj in zip(rho_dot, P[1:])) + 0 * P[0]
    return _closed_loop_blocks(md, g, lam), Pr, dP


def _gains_lists(ctrl: Controller) -> dict:
    return {k: [np.asarray(c) for c in ctrl.gains[k]] for k in GAIN_KEYS}


@dataclass
class WholeBoxAnalysis:
    """gamma certified on the whole box by the lifted LMI at the vertices; the LKF (P, Q, R),
    the multiplier G, the worst eigenvalue of the imposed LMIs re-checked with numpy, the
    solver's report, and the number of LMIs."""

    gamma: float
    P: list
    Q: np.ndarray
    R: np.ndarray
    G: np.ndarray
    max_eig: float
    n_lmis: int
    status: str
    seconds: float
    W: dict | None = None  # the Wirtinger functional's extra LKF blocks (None: Jensen)
    functional: str = "jensen"


def _neg_lkf(v, rho, W):
    """-P(rho) (Jensen) or -Pa(rho) (Wirtinger): must be < 0 at the vertices (Pa is affine in rho)."""
    Pr = affine_eval(v["P"], rho)
    return -Pr if W is None else -wirtinger_pa(Pr, W)


def _vertex_lmi(plant, rho, rd, lam, v, functional):
    if functional == Functional.WIRTINGER:
        return lifted_wirtinger_lmi(plant, rho, rd, lam, v["gains"], v["P"], v["Q"], v["R"], v["W"], v["G"], v["gamma"])
    return lifted_lmi(plant, rho, rd, lam, v["gains"], v["P"], v["Q"], v["R"], v["G"], v["gamma"])


def _vertex_set(plant):
    lams = tuple(dict.fromkeys(float(x) for x in plant.lam_range))
    return plant.box.vertices(), plant.box.rate_vertices(), lams


def numeric_worst(plant, gains, P, Q, R, G, gamma, W: dict | None = None) -> float:
    """Largest eigenvalue of every imposed LMI (the vertex LMIs, the LKF's positivity at the
    vertices, -Q, -R; with the Wirtinger blocks W also -Q2 and the reciprocally convex matrix)."""
    verts, rates, lams = _vertex_set(plant)
    neg = [-Q, -R] + ([-W["Q2"], -wirtinger_rc(R, W["S"])] if W is not None else [])
    worst = max(float(np.linalg.eigvalsh(M)[-1]) for M in neg)
    functional = "jensen" if W is None else "wirtinger"
    v = {"gains": gains, "P": P, "Q": Q, "R": R, "G": G, "gamma": gamma, "W": W}
    for rho in verts:
        worst = max(worst, float(np.linalg.eigvalsh(_neg_lkf(v, rho, W))[-1]))
        for rd in rates:
            for lam in lams:
                M = _vertex_lmi(plant, rho, rd, lam, v, functional)
                worst = max(worst, float(np.linalg.eigvalsh(0.5 * (M + M.T))[-1]))
    return worst


def check_multi_affine(plant, ctrl: Controller, tol: float = 1e-9) -> float:
    """Largest deviation from affinity of the closed-loop blocks along any parameter axis (at
    every vertex, midpoint against the mean of the ends, lam at both ends); raises ValueError
    when it exceeds ``tol`` (relative), since then the vertices do not cover the box."""
    gains = _gains_lists(ctrl)
    verts, _, lams = _vertex_set(plant)
    lo, hi = plant.box.lower, plant.box.upper
    worst = 0.0
    for rho in verts:
        for j in range(plant.s):
            a, b = rho.copy(), rho.copy()
            a[j], b[j] = lo[j], hi[j]
            m = 0.5 * (a + b)
            for lam in lams:
                blk = [_closed_loop_blocks(plant.modal(r, lam), {k: affine_eval(gains[k], r) for k in GAIN_KEYS}, lam)
                       for r in (a, m, b)]
                for xa, xm, xb in zip(*blk):
                    scale = max(1.0, float(np.abs(xa).max(initial=0)), float(np.abs(xb).max(initial=0)))
                    worst = max(worst, float(np.abs(xm - 0.5 * (xa + xb)).max(initial=0)) / scale)
    if worst > tol:
        raise ValueError(f"plant {plant.name!r}: the closed loop is not affine along a parameter axis "
                         f"(relative deviation {worst:.2e}): the vertex certificate does not cover the box")
    return worst


class LiftedBuilder:
    """One step's problem: the lifted LMI at every vertex, the LKF > 0 at the vertices, Q, R > 0
    (and for the Wirtinger functional Q2 > 0 and the reciprocally convex matrix > 0)."""

    def __init__(self, plant, spec, fixed, eps, functional: str = "jensen"):
        from lpvctrl.lmi.affine import VarLayout

        functional = check_functional(functional)
        self.plant, self.fixed, self.eps, self.functional = plant, fixed, eps, functional
        self.layout = VarLayout(spec)

    def vars(self, v):
        out = dict(self.fixed)
        out.update({k: v[k] for k in v})
        if self.functional == Functional.WIRTINGER:
            out["W"] = {k: out[k] for k in WIRTINGER_KEYS}
        return out

    def lmis(self):
        """[(f0, F)] of every imposed LMI (margin eps added by the solve) and the gamma index."""
        from lpvctrl.lmi.affine import lmi_coefficients

        plant, lay, wirt = self.plant, self.layout, self.functional == Functional.WIRTINGER
        basis = lay.basis_chunks()
        out = []

        def add(fun):
            out.append(lmi_coefficients(lambda v: fun(self.vars(v)), lay, basis))

        verts, rates, lams = _vertex_set(plant)
        add(lambda v: -v["Q"])
        add(lambda v: -v["R"])
        if wirt:
            add(lambda v: -v["Q2"])
            add(lambda v: -wirtinger_rc(v["R"], v["S"]))
        for rho in verts:
            add(lambda v, rho=rho: _neg_lkf(v, rho, v.get("W")))
            for rd in rates:
                for lam in lams:
                    add(lambda v, rho=rho, rd=rd, lam=lam: _vertex_lmi(plant, rho, rd, lam, v, self.functional))
        k, _ = lay.offsets[[n for n, _, _ in lay.spec].index("gamma")]
        return out, k, len(verts) * len(rates) * len(lams)

    def solve(self, solver: str):
        """Minimise gamma; returns (unpacked values, status string, number of vertex LMIs).
        solver "direct": Clarabel on the problem data (lpvctrl.lmi.lmisolve); otherwise through cvxpy."""
        lmis, k, n = self.lmis()
        e = np.zeros(self.layout.size)
        e[k] = 1.0
        if solver.lower() == "direct":
            from lpvctrl.lmi.lmisolve import LMIProblem

            lp = LMIProblem(self.layout.size)
            for f0, F in lmis:
                lp.add_lmi(f0, F, self.eps)
            lp.add_linear(e, 0.0)
            x, rep = lp.solve(e, label="V-K step")
            return self.layout.unpack(x), rep.status, n
        import cvxpy as cp

        from lpvctrl.lmi.affine import lmi_constraint
        from lpvctrl.lmi.solvers import solve

        x = cp.Variable(self.layout.size, name="x")
        cons = [lmi_constraint(x, f0, F, self.eps) for f0, F in lmis]
        prob = cp.Problem(cp.Minimize(e @ x), cons + [e @ x >= 0])
        rep = solve(prob, solver, label="V-K step")
        return self.layout.unpack(x.value), rep.status, n


def lkf_spec(plant, include_G: bool, functional: str = "jensen"):
    functional = check_functional(functional)
    d, s, nw = 2 * plant.n, plant.s, plant.nw
    spec = [(f"P[{j}]", (d, d), True) for j in range(s + 1)] + [("Q", (d, d), True), ("R", (d, d), True)]
    if functional == Functional.WIRTINGER:
        spec += wirtinger_spec(d)
    if include_G:
        spec.append(("G", ((6 if functional == Functional.WIRTINGER else 3) * d + nw, d), False))
    return spec + [("gamma", (), False)]


def analyze_whole_box(plant, ctrl: Controller, *, solver: str = "SDPA", eps: float = 1e-7,
                      functional: str = "jensen") -> WholeBoxAnalysis:
    """Minimise gamma over (P, Q, R, G) (and the Wirtinger blocks) for a fixed controller: the
    lifted LMI at the vertices, valid on the whole box (see the module docstring and
    :func:`lifted_wirtinger_lmi`). Raises Infeasible / SolverFailed."""
    t0 = time.perf_counter()
    functional = check_functional(functional)
    ctrl.check_plant(plant)
    check_multi_affine(plant, ctrl)
    gains = _gains_lists(ctrl)
    b = LiftedBuilder(plant, lkf_spec(plant, True, functional), {"gains": gains}, eps, functional)
    v, status, n = b.solve(solver)
    g = float(np.asarray(v["gamma"]).reshape(()))
    W = {k: v[k] for k in WIRTINGER_KEYS} if functional == Functional.WIRTINGER else None
    worst = numeric_worst(plant, gains, v["P"], v["Q"], v["R"], v["G"], g, W)
    return WholeBoxAnalysis(g, list(v["P"]), v["Q"], v["R"], v["G"], worst, n, status, time.perf_counter() - t0,
                            W=W, functional=functional)
