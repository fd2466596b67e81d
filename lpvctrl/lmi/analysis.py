"""The delay-dependent bounded-real lemma (MATH §3.3, the paper's (32)) for a fixed closed loop,
with the options of MATH §9 that make a certificate cover what a physical run does.

One builder, :func:`analyze`, with options (each re-derived here; where MATH §9 is wrong or
incomplete the docstring says so):

Decision variables: P(rho) = P0 + sum_{j in P-params} rho_j P_j (d x d sym), constant Q, R
(d x d sym), one multiplier D_j per mismatched parameter, gamma.

``delay_rate``
    "grad" (default): tau_dot = grad tau . rho_dot at the same rate vertex as P_dot (MATH §3.3).
    A float d in [0, 1): any delay with |tau_dot| <= d. Theta is increasing in tau_dot (its only
    tau_dot term is +tau_dot Q with Q >= 0), so tau_dot = d at every rate vertex covers it.
    "any" (MATH §9.1): Q = 0. V then has no term whose derivative contains tau_dot, and Jensen's
    bound on the R-term holds pointwise for every measurable tau(t) in [0, tau_bar]. Re-derived
    and correct, with one condition MATH §9.1 leaves unsaid: the decomposition needs ONE delay
    tau(t) shared by every link and by each agent's own delayed term (P_ii x_k,i(t - tau)). A
    sample-and-hold exchange is covered when all agents sample at the same instants (or when
    the hold is the same on every link); independent per-link ages are not decomposable.
``p_params`` / rate = inf (MATH §9.2): P does not depend on a parameter whose rate bound is inf
    (its P_j is dropped, so P_dot has no rho_dot_j term). Re-derived and correct. tau must then
    not depend on it unless delay_rate = "any" (else tau_dot is unbounded): a clear error.
``channels`` (MATH §9.3, agent-to-agent scheduling mismatch rho_i = rho_bar + delta_i,
    |delta_ij| <= dbar_j, no rate bound on delta). Each channel j gives G_j(lam), the
    rho_j-coefficient of the closed loop [[A1, A2, B], [C1, C2, D]] ((d + nz) x (2d + nw)), and
    dbar_j. G_j = L_j R_j(lam) with L_j an orthonormal basis of the column space of G_j at both
    lam ends (so the a- and b-parts share it), p_j = (Delta_j (x) I) q_j, q_j = R_j [xi; xi_tau; w].
    Re-derived: the modal coupling is p^_j = (U^T Delta_j U (x) I) q^_j with M = U^T Delta_j U
    symmetric and M^2 <= dbar_j^2 I, hence for ANY D_j > 0 (not only a scalar eps_j I, as MATH
    §9.3 writes): sum_k p^_jk^T D_j p^_jk = q^T (M^2 (x) D_j) q <= dbar_j^2 sum_k q^_jk^T D_j q^_jk.
    multiplier="full" uses a full symmetric D_j > 0 (less conservative, and independent of how
    G_j is factored); multiplier="scalar" is MATH's eps_j I. The S-procedure term
    dbar^2 q^T D q - p^T D p is added per mode; Schur complements give Theta_het below, linear in
    (P, Q, R, D, gamma) for fixed dbar. MATH §9.3 is incomplete in two places: the delay must be
    common (tau(rho_i) per agent would give a different delay per link; a parameter the delay
    depends on can be mismatched only in the gains, with one common tau(t) -- e.g. with
    delay_rate="any"), and its "(zero in the p slots)" C_qj is right only because the mismatch
    coefficients multiply (xi, xi_tau, w), never p itself (true: the deviation is first order).
``region``
    "grid": Theta < 0 on the given points (the gridding caveat: nothing is claimed between them).
    "box": the whole box. For a closed loop affine in rho (checked numerically: an error
    otherwise) Theta is quadratic in rho (P affine times the affine blocks), so Theta < 0 at the
    box vertices x rate vertices x {lam_min, lam_max} together with the multi-convexity
    d^2 Theta / d rho_j^2 >= 0 along each axis at both lam ends (Gahinet, Apkarian & Chilali 1996)
    gives Theta < 0 on the whole box: lam_max(Theta) is then convex along each axis. The
    curvature of axis j is the rho_j^2 coefficient; it is independent of rho_dot and gamma and
    affine in lam. Its rows and columns that are structurally zero are dropped; a row whose
    diagonal is structurally zero but whose off-diagonal entries are not forces those entries to
    be zero (PSD), and is imposed so, as linear equalities (this is what makes multi-convexity
    conservative here: P_j A2_j = 0 and P_j B_j = 0 are then required).

Theta_het, blocks ordered (xi, xi_tau, w, p_1..p_m, z, s, q_1..q_m):
    [ He(P A1) + P_dot + Q - R   P A2 + R        P B     P Lx_j    C1^T    tb A1^T R    dbar_j Rx_j^T D_j ]
    [ *                          -(1-td) Q - R   0       0         C2^T    tb A2^T R    dbar_j Rt_j^T D_j ]
    [ *                          *               -g I    0         D^T     tb B^T R     dbar_j Rw_j^T D_j ]
    [ *                          *               *       -D_j      Lz_j^T  tb Lx_j^T R  0                 ]
    [ *                          *               *       *         -g I    0            0                 ]
    [ *                          *               *       *         *       -R           0                 ]
    [ *                          *               *       *         *       *            -D_j              ]
Every returned LMI is re-checked with numpy eigenvalues at the solution; with region="box" a
solver-free bound max_vertex_eig + sum_j max(0, -min eig C_j) h_j^2 (h_j the half width) proves
Theta < 0 on the box even when the curvature holds only to solver accuracy, and Theta is also
evaluated on a fine grid as a sanity check between the vertices.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np
from scipy import sparse

from lpvctrl.lmi import witness
from lpvctrl.lmi.size import check_analysis_size

from lpvctrl.model.modal import ClosedLoop
from lpvctrl.options import AnalysisOptions, ControllerRho, DelayRate, Form, Functional, Multiplier, Region
from lpvctrl.lmi.solvers import CERTIFY_SOLVER, Infeasible, SolveReport, SolverFailed, solve
from lpvctrl.lmi.affine import VarLayout, bblock, lmi_coefficients, tr

__all__ = ["AnalysisResult", "Channel", "analyze", "theta_blocks", "theta_reduced", "theta_wirtinger", "wirtinger_pa",
           "wirtinger_rc", "wirtinger_form", "wirtinger_spec", "WIRTINGER_KEYS", "check_functional", "max_delay", "analyze_controller",
           "certificate_points", "delay_rate_spec", "mismatch_channels", "largest_mismatch"]


# ---------------------------------------------------------------------------------------------
# options
def delay_rate_spec(delay, box, delay_rate="grad") -> tuple[bool, Callable[[np.ndarray], float]]:
    """(use_Q, tau_dot(rho_dot)) of a delay rate (a :class:`lpvctrl.options.DelayRate`, or its
    text or number, parsed here); ValueError naming the field (:meth:`DelayRate.tau_dot`)."""
    dr = DelayRate.parse(delay_rate)
    return dr.uses_Q, dr.tau_dot(delay, box)


@dataclass(frozen=True)
class Channel:
    """A mismatch channel of MATH §9.3 for parameter ``param`` (index j): dbar (its bound) and
    G[lam] = the rho_j-coefficient of [[A1, A2, B], [C1, C2, D]] of the closed loop at that lam."""

    param: int
    dbar: float
    G: dict


def _loop_matrix(cl: ClosedLoop) -> np.ndarray:
    return np.block([[cl.A1, cl.A2, cl.B], [cl.C1, cl.C2, cl.D]])


def mismatch_channels(plant, ctrl, dbar, controller_rho: str = "own") -> list[Channel]:
    """The channels of MATH §9.3 for ``dbar`` (s,) (zero entries: no mismatch on that parameter).

    controller_rho="own": each agent's controller also runs on its own rho_i (the controller's
    rho_j coefficients enter G_j); "common": the controllers share rho_bar, only the plants see
    rho_i. The coefficient is a difference of closed loops at rho_bar + e_j and rho_bar, checked
    to be the same at two rho_bar (the closed loop must be affine in rho; ValueError otherwise).
    """
    from lpvctrl.model.modal import closed_loop

    dbar = np.asarray(dbar, float).reshape(-1)
    if dbar.shape != (plant.s,) or np.any(~np.isfinite(dbar)) or np.any(dbar < 0):
        raise ValueError(f"mismatch: expected {plant.s} finite bounds >= 0 (one per parameter {list(plant.params)}), "
                         f"got {np.asarray(dbar).tolist()}")
    controller_rho = ControllerRho.parse(controller_rho)
    lams = tuple(dict.fromkeys(plant.lam_range))
    c0 = 0.5 * (plant.box.lower + plant.box.upper)
    c1 = plant.box.lower + 0.31 * (plant.box.upper - plant.box.lower)
    out = []
    for j in np.flatnonzero(dbar > 0):
        e = np.zeros(plant.s)
        e[j] = 1.0
        G = {}
        for lam in lams:
            coeffs = []
            for c in (c0, c1):
                rc = c + e if controller_rho == ControllerRho.OWN else c
                hi = _loop_matrix(closed_loop(plant, ctrl.at(rc), c + e, lam))
                coeffs.append(hi - _loop_matrix(closed_loop(plant, ctrl.at(c), c, lam)))
            scale = max(1.0, np.abs(coeffs[0]).max())
            if np.abs(coeffs[0] - coeffs[1]).max() > 1e-9 * scale:
                raise ValueError(f"mismatch: the closed loop is not affine in {plant.params[j]!r} "
                                 "(its rho-coefficient differs between two points); MATH §9.3 needs it affine")
            G[float(lam)] = coeffs[0]
        out.append(Channel(int(j), float(dbar[j]), G))
    return out


def _factor_channel(ch: Channel, d: int, nz: int, nw: int, tol: float = 1e-10):
    """L (d + nz, r) orthonormal basis of the column space of G at every lam; R[lam] = L^T G[lam]."""
    stack = np.hstack(list(ch.G.values()))
    U, S, _ = np.linalg.svd(stack, full_matrices=False)
    r = int(np.sum(S > tol * max(1.0, S[0] if S.size else 0.0)))
    L = U[:, :r]
    Rs = {lam: L.T @ G for lam, G in ch.G.items()}
    return L[:d], L[d:], Rs, r


# ---------------------------------------------------------------------------------------------
@dataclass
class AnalysisResult:
    """gamma: certified bound (nan for stability-only); P: list of (d, d) coefficient matrices
    (s + 1, zeros for parameters P does not depend on); Q (zeros when delay_rate="any"), R: (d, d);
    D: one multiplier per mismatch channel; report: the solver's SolveReport; n_lmis: how many
    Theta LMIs were imposed; points: where (the vertices for region="box"); max_eig: the largest
    eigenvalue of every imposed (negative-definite) LMI at the solution, by numpy; for
    region="box": curvature_min_eig (per axis, the smallest eigenvalue of each curvature at the
    solution), box_bound (solver-free upper bound on max eig Theta over the whole box, < 0 proves
    it) and fine_max_eig (Theta on a fine grid, a sanity check between the vertices)."""

    gamma: float
    P: list
    Q: np.ndarray
    R: np.ndarray
    report: SolveReport
    n_lmis: int
    points: np.ndarray
    D: list = field(default_factory=list)
    region: str = "grid"
    max_eig: float = float("nan")
    curvature_min_eig: dict = field(default_factory=dict)
    box_bound: float = float("nan")
    fine_max_eig: float = float("nan")
    fine_points: int = 0
    seconds: float = 0.0
    x: np.ndarray | None = field(default=None, repr=False)
    form: str = "schur"
    schur_max_eig: float = float("nan")
    extra: dict = field(default_factory=dict, repr=False)
    functional: str = "jensen"

    @property
    def holds(self) -> bool:
        """The numpy re-checks all pass: every imposed LMI and Theta_het at the solution, and with
        region="box" the solver-free box bound and the fine grid between the vertices."""
        return bool(self.max_eig < 0 and self.schur_max_eig < 0
                    and (self.region != Region.BOX or (self.box_bound < 0 and self.fine_max_eig < 0)))


def _assemble(U: dict, sizes: list) -> np.ndarray:
    """The symmetric block matrix with upper blocks U[i, j] (i <= j; the lower ones transposed,
    missing ones zero), empty block rows dropped; batched blocks allowed."""
    n_b = len(sizes)
    rows = []
    for i in range(n_b):
        row = []
        for j in range(n_b):
            if (i, j) in U:
                row.append(U[i, j])
            elif (j, i) in U:
                row.append(tr(U[j, i]))
            else:
                row.append(np.zeros((sizes[i], sizes[j])))
        rows.append(row)
    keep = [i for i, sz in enumerate(sizes) if sz > 0]
    return bblock([[rows[i][j] for j in keep] for i in keep])


def _theta(cl: ClosedLoop, P, dP, Q, R, g, tau_bar: float, tau_dot: float, chans, reduced: bool):
    """Theta_het (``reduced`` False; g = gamma) or its reduced form (g = mu): one builder, the
    blocks they share written once. Block order (xi, xi_tau, w, p_1..p_m, [z, s,] q_1..q_m)."""
    d, nw, nz = cl.d, cl.B.shape[1], cl.C1.shape[0]
    A1, A2, B, C1, C2, Dd = cl.A1, cl.A2, cl.B, cl.C1, cl.C2, cl.D
    tb = tau_bar
    g = _gamma_batch(g)
    Qz = 0 * R if Q is None else Q
    m = len(chans)
    rs = [c[2].shape[0] for c in chans]
    sizes = [d, d, nw] + rs + ([] if reduced else [nz, d]) + rs
    iz, i_s = 3 + m, 4 + m
    U: dict = {}
    U[0, 0] = P @ A1 + tr(A1) @ tr(P) + dP + Qz - R
    U[0, 1] = P @ A2 + R
    U[0, 2] = P @ B
    U[1, 1] = -(1.0 - tau_dot) * Qz - R
    U[2, 2] = -g * np.eye(nw)
    if not reduced:
        U[0, iz], U[1, iz], U[2, iz] = tr(C1), tr(C2), tr(Dd)
        U[0, i_s], U[1, i_s], U[2, i_s] = tb * (tr(A1) @ R), tb * (tr(A2) @ R), tb * (tr(B) @ R)
        U[iz, iz] = -g * np.eye(nz)
        U[i_s, i_s] = -R
    for k, (Lx, Lz, Rk, dbar, Dk) in enumerate(chans):
        ip, iq = 3 + k, (3 if reduced else 5) + m + k
        U[0, ip] = P @ Lx
        U[ip, ip] = -Dk
        if not reduced:
            U[ip, iz] = tr(Lz)
            U[ip, i_s] = tb * (tr(Lx) @ R)
        Rx, Rt, Rw = Rk[:, :d], Rk[:, d:2 * d], Rk[:, 2 * d:]
        U[0, iq] = dbar * (tr(Rx) @ Dk)
        U[1, iq] = dbar * (tr(Rt) @ Dk)
        U[2, iq] = dbar * (tr(Rw) @ Dk)
        U[iq, iq] = -Dk
    out = _assemble(U, sizes)
    if not reduced:
        return out
    # the eliminated z and s blocks: tb^2 Ar^T R Ar + Cr^T Cr on (xi, xi_tau, w, p), zero on q
    Ar = np.concatenate([A1, A2, B] + [c[0] for c in chans], axis=-1)
    Cr = np.concatenate([C1, C2, Dd] + [c[1] for c in chans], axis=-1)
    quad = tb ** 2 * (tr(Ar) @ R @ Ar) + tr(Cr) @ Cr
    nq = sum(rs)
    if nq:
        z = np.zeros(np.shape(quad)[:-2] + (quad.shape[-2], nq))
        quad = bblock([[quad, z], [tr(z), np.zeros(np.shape(quad)[:-2] + (nq, nq))]])
    return out + quad


def theta_blocks(cl: ClosedLoop, P, dP, Q, R, gamma, tau_bar: float, tau_dot: float, chans=()):
    """Theta (Theta_het with mismatch channels) of the module docstring from numpy values of P, dP,
    Q (None: Q = 0), R (d, d) and gamma, batched (B, ...) or not. chans: tuples
    (Lx (d, r), Lz (nz, r), R (r, 2d + nw), dbar, D (r, r) or batched)."""
    return _theta(cl, P, dP, Q, R, gamma, tau_bar, tau_dot, chans, reduced=False)


def theta_reduced(cl: ClosedLoop, P, dP, Q, R, mu, tau_bar: float, tau_dot: float, chans=()):
    """The reduced form of Theta (``form="reduced"`` of :func:`analyze`), blocks (xi, xi_tau, w,
    p_1..p_m, q_1..q_m): the z and s blocks of Theta_het eliminated by their Schur complements,

        Theta_core(P, Q, R, D; w block -mu I) + tb^2 Ar^T R Ar + Cr^T Cr,
        Ar = [A1, A2, B, Lx_1..Lx_m],  Cr = [C1, C2, D, Lz_1..Lz_m],

    in the LKF scaled by gamma (P = gamma P_schur, likewise Q, R, D) and mu = gamma^2. Multiplying
    Theta_het < 0 by gamma > 0 and taking both Schur complements shows the two are the same
    condition; this one is linear in (P, Q, R, D, mu) for a FIXED closed loop and smaller by nz + d
    rows, which is what makes the analysis solve cheaper (the Schur complement of an SDP
    interior-point step grows with the square of the block size). Arguments as
    :func:`theta_blocks`, with mu in place of gamma."""
    return _theta(cl, P, dP, Q, R, mu, tau_bar, tau_dot, chans, reduced=True)


def theta_wirtinger(cl: ClosedLoop, P, dP, Q1, Q2, R, Pa: dict, S, gamma, tau: float, tau_bar: float,
                    tau_dot: float):
    """The bounded-real LMI of the augmented Wirtinger functional (``functional="wirtinger"`` of
    :func:`analyze`), blocks (eta = [xi, xi_tau, xi_h, nu1, nu2, w], z, s), h = tau_bar:

        V = zeta^T Pa zeta + int_{t-tau(t)}^t xi^T Q1 xi + int_{t-h}^t xi^T Q2 xi
            + h int_{-h}^0 int_{t+theta}^t xi'^T R xi',
        zeta = [xi; tau nu1; (h - tau) nu2],  nu1 = mean of xi on [t - tau, t], nu2 on [t - h, t - tau],
        Pa = [[P(rho), P12, P13], [*, P22, P23], [*, *, P33]].

    zeta' = [xi'; xi - (1 - tau_dot) xi_tau; (1 - tau_dot) xi_tau - xi_h]. The R-integral is split
    at t - tau; Wirtinger's inequality (Seuret & Gouaisbaut 2013) bounds each piece by its length's
    reciprocal times e^T diag(R, 3R) e, with e = [xi - xi_tau; xi + xi_tau - 2 nu1] and
    [xi_tau - xi_h; xi_tau + xi_h - 2 nu2], and the reciprocally convex lemma (Park, Ko & Jeong
    2011) bounds the sum by Gamma^T [[R~, S], [S^T, R~]] Gamma for any S with that matrix >= 0,
    for every tau in [0, h] (the 1/tau and 1/(h - tau) weights never enter). The result,
        Psi = He(Z^T Pa Z') + E_xi^T (P_dot + Q1 + Q2) E_xi - (1 - tau_dot) E_tau^T Q1 E_tau
              - E_h^T Q2 E_h - Gamma^T [[R~, S], [S^T, R~]] Gamma - gamma E_w^T E_w,
        [[Psi, C_eta^T, h A_eta^T R], [*, -gamma I, 0], [*, *, -R]] < 0,
    with xi' = A_eta eta = A1 xi + A2 xi_tau + B w and z = C_eta eta, is affine in tau (for fixed
    rho), affine in tau_dot and linear in (P, Q1, Q2, R, Pa, S, gamma). With the extra blocks of
    Pa near zero, S = 0 and Q2 = 0 it contains the Jensen bound of Theta_het, so its optimum is
    never worse. Pa: dict P12, P13, P23 (d, d), P22, P33 (d, d) symmetric; S (2d, 2d); batched
    arrays allowed; Q1 None: no Q1 term.
    """
    d, nw, nz = cl.d, cl.B.shape[1], cl.C1.shape[0]
    h = float(tau_bar)
    N = 5 * d + nw
    eye = np.eye(N)
    E0, E1, E2, E3, E4 = (eye[k * d:(k + 1) * d] for k in range(5))
    E5 = eye[5 * d:]
    A_eta = cl.A1 @ E0 + cl.A2 @ E1 + cl.B @ E5
    C_eta = cl.C1 @ E0 + cl.C2 @ E1 + cl.D @ E5
    g = _gamma_batch(gamma)
    Psi = wirtinger_form(wirtinger_pa(P, Pa), dP, Q1, Q2, R, S, g, tau, h, tau_dot, A_eta, (E0, E1, E2, E3, E4, E5))
    U = {(0, 0): Psi, (0, 1): C_eta.T, (0, 2): h * (A_eta.T @ R), (1, 1): -g * np.eye(nz), (2, 2): -R}
    return _assemble(U, [N, nz, d])


WIRTINGER_KEYS = ("Q2", "P12", "P13", "P23", "P22", "P33", "S")


def check_functional(functional) -> Functional:
    """The :class:`lpvctrl.options.Functional` of ``functional``; ValueError unless it is
    "jensen" or "wirtinger"."""
    return Functional.parse(functional)


def wirtinger_spec(d: int) -> list:
    """The decision variables the Wirtinger functional adds to P, Q (Q1), R: VarLayout spec entries
    named as WIRTINGER_KEYS (Q2, P22, P33 symmetric; P12, P13, P23 and S full)."""
    return [("Q2", (d, d), True), ("P12", (d, d), False), ("P13", (d, d), False), ("P23", (d, d), False),
            ("P22", (d, d), True), ("P33", (d, d), True), ("S", (2 * d, 2 * d), False)]


def _gamma_batch(gamma):
    """gamma as a float or a (B, 1, 1) batch (the coefficient extraction passes it batched)."""
    g = np.asarray(gamma, float) if not hasattr(gamma, "shape") else gamma
    return g.reshape(g.shape[:1] + (1, 1)) if np.ndim(g) >= 1 else g


def wirtinger_pa(P, W: dict):
    """Pa = [[P, P12, P13], [*, P22, P23], [*, *, P33]], the augmented functional's quadratic part
    (W holds P12, P13, P23, P22, P33; batched or not)."""
    return bblock([[P, W["P12"], W["P13"]], [tr(W["P12"]), W["P22"], W["P23"]],
                   [tr(W["P13"]), tr(W["P23"]), W["P33"]]])


def wirtinger_rc(R, S):
    """[[R~, S], [S^T, R~]] with R~ = diag(R, 3R): the reciprocally convex lemma's matrix (>= 0)."""
    zd = np.zeros(R.shape[-2:])
    Rt = bblock([[R, zd], [zd, 3.0 * R]])
    return bblock([[Rt, S], [tr(S), Rt]])


def wirtinger_form(Pa, dP, Q1, Q2, R, S, g, tau: float, tau_bar: float, tau_dot: float, Xd, E):
    """The augmented functional's bound on V' - g |w|^2, without its h^2 xi'^T R xi' term, as a
    quadratic form in the coordinates that the selections E = (E_xi, E_tau, E_h, E_nu1, E_nu2, E_w)
    and the map Xd of xi' are written in: Xd = A_eta with xi' eliminated (:func:`theta_wirtinger`),
    or the selection of xi' when it is a coordinate (the lifted form in lpvctrl.lmi.lifted).

        He(Z^T Pa Z') + E_xi^T (P_dot + Q1 + Q2) E_xi - (1 - tau_dot) E_tau^T Q1 E_tau - E_h^T Q2 E_h
        - Gamma^T wirtinger_rc(R, S) Gamma - g E_w^T E_w,
    Z = [E_xi; tau E_nu1; (h - tau) E_nu2], Z' = [Xd; E_xi - (1 - tau_dot) E_tau; (1 - tau_dot) E_tau - E_h],
    Gamma = [E_xi - E_tau; E_xi + E_tau - 2 E_nu1; E_tau - E_h; E_tau + E_h - 2 E_nu2]. Q1 None: no Q1."""
    Ex, Et, Eh, E1, E2, Ew = E
    h, tau, td = float(tau_bar), float(tau), float(tau_dot)
    Z = np.vstack([Ex, tau * E1, (h - tau) * E2])
    batch = np.shape(Xd)[:-2]
    Zd = np.concatenate([Xd, np.broadcast_to(Ex - (1.0 - td) * Et, batch + Ex.shape),
                         np.broadcast_to((1.0 - td) * Et - Eh, batch + Ex.shape)], axis=-2)
    Q1z = 0 * R if Q1 is None else Q1
    Gam = np.vstack([Ex - Et, Ex + Et - 2.0 * E1, Et - Eh, Et + Eh - 2.0 * E2])
    M = Z.T @ Pa @ Zd
    return (M + tr(M) + Ex.T @ (dP + Q1z + Q2) @ Ex - (1.0 - td) * (Et.T @ Q1z @ Et) - Eh.T @ Q2 @ Eh
            - Gam.T @ wirtinger_rc(R, S) @ Gam - g * (Ew.T @ Ew))


def _affine_check(system, lower, upper, lams) -> None:
    """region="box" needs the closed loop affine in rho: compare it at a random point with the
    affine interpolation from the centre and the axis points."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    c, h = 0.5 * (lower + upper), 0.5 * (upper - lower)
    r = lower + np.random.default_rng(7).uniform(0.1, 0.9, lower.shape) * (upper - lower)
    for lam in lams:
        M0 = _loop_matrix(system(c, lam))
        pred = M0.copy()
        for j in range(len(c)):
            e = np.zeros_like(c)
            e[j] = h[j]
            pred += (r[j] - c[j]) / h[j] * (_loop_matrix(system(c + e, lam)) - M0)
        got = _loop_matrix(system(r, lam))
        if np.abs(got - pred).max() > 1e-8 * max(1.0, np.abs(got).max()):
            raise ValueError("region='box': the closed loop is not affine in rho (so Theta is not quadratic and "
                             "vertices plus multi-convexity do not cover the box); use region='grid'")


# ---------------------------------------------------------------------------------------------
#: the solvers an analysis problem is handed to as data (LMIProblem.solve_sdpa) instead of through
#: cvxpy: the same problem (tests/test_lmisolve_sdpa.py solves one both ways)
DIRECT_SOLVERS = ("SDPA",)


# the analysis as a problem object: options -> build the LMIs -> solve (fallback solvers) ->
# evaluate at a solution with numpy -> the box bound and the fine grid; the retries (the reduced
# form falling back to Theta_het, region="box" with a ten times larger margin) are loops in
# :func:`_solve_forms` and :func:`_solve_margins`, not recursion.
@dataclass(frozen=True)
class _Options:
    """The arguments of :func:`analyze`, checked (:meth:`checked`); ``form`` is then "reduced"
    (falls back to Theta_het), "reduced-only" or "schur"; a problem is built with "reduced" or "schur"."""

    system: Callable[[np.ndarray, float], ClosedLoop]
    points: np.ndarray | None
    rate_vertices: np.ndarray
    lams: Sequence[float]
    tau_bar: float
    tau_grad: np.ndarray | None
    affine_P: bool
    p_params: Sequence[bool] | None
    delay_rate: object
    tau_dot: Callable[[np.ndarray], float] | None
    channels: Sequence[Channel]
    multiplier: str
    region: str
    box: tuple | None
    fine: int
    gamma_fixed: float | None
    eps: float
    form: str
    functional: str
    tau_of: Callable[[np.ndarray], float] | None
    solver: str
    fallback: Sequence[str]
    progress: bool
    label: str

    def checked(self) -> "_Options":
        """ValueError naming the option for a bad value or combination: the option types and the
        cross-option rules are :class:`lpvctrl.options.AnalysisOptions`' (the Wirtinger functional
        needs delay_rate grad and no mismatch channel, and has no reduced form: form becomes "schur")."""
        a = AnalysisOptions(delay_rate=self.delay_rate, region=self.region, multiplier=self.multiplier,
                            functional=self.functional, form=self.form,
                            mismatch=tuple(float(c.dbar) for c in self.channels) or None)
        o = replace(self, delay_rate=a.delay_rate, region=a.region, multiplier=a.multiplier, form=a.form,
                    functional=a.functional)
        if o.gamma_fixed is not None and not (np.isfinite(o.gamma_fixed) and o.gamma_fixed > 0):
            raise ValueError(f"gamma_fixed: expected a finite gamma > 0, got {o.gamma_fixed!r}")
        if o.region == Region.BOX and o.box is None:
            raise ValueError("region='box' needs box=(lower, upper)")
        return o


def _tau_dot_fn(o: _Options, s: int, tau_grad: np.ndarray) -> tuple[bool, Callable[[np.ndarray], float]]:
    """(use_Q, tau_dot(rho_dot)) of the checked options: tau_dot given, or the DelayRate's (grad:
    tau_grad . rho_dot, a bound d, or any: Q = 0)."""
    dr: DelayRate = o.delay_rate
    if o.tau_dot is not None:
        return True, o.tau_dot
    if dr.is_any:
        return False, (lambda rd: 0.0)
    if dr.is_grad:
        return True, (lambda rd: float(rd @ tau_grad) if s else 0.0)
    d_ = dr.bound
    return True, (lambda rd: d_)


class _AnalysisProblem:
    """One analysis problem at one form ("reduced" or "schur") and one margin ``eps``: its LMIs
    built (:meth:`_build_grid`, :meth:`_build_variables`, :meth:`_build_lmis`,
    :meth:`_build_curvatures`, :meth:`_build_objective`), each fed to the witness key as it is
    built; :meth:`from_witness` answers it from a stored witness (re-checked in full),
    :meth:`solve` with the solver and its fallbacks, :meth:`evaluate` re-checks a solution with
    numpy and :meth:`finish` adds the fine-grid check and keeps the witness."""

    def __init__(self, o: _Options, t_start: float):
        assert o.form in (Form.REDUCED, Form.SCHUR), o.form
        self.o, self.t_start = o, t_start
        self.wirt = o.functional == Functional.WIRTINGER
        self.reduced = o.form == Form.REDUCED
        self.region, self.eps = o.region, o.eps
        self._build_grid()
        self._build_variables()
        # the constraints as numbers: ("lmi", f0, F, margin): f0 + sum x_k F_k <= -margin I, or
        # ("eq", a, b): a @ x + b == 0; cvxpy's problem is built from them only for a solve (a
        # problem answered by its witness never imports cvxpy)
        self.cons: list = []
        self._x = self._prob = None
        self.lmis: list = []  # (kind, fun, margin): "neg": fun <= -margin I
        self._build_lmis()
        self.curv_funs: list = []
        if self.region == Region.BOX:
            self._build_curvatures()
        self._build_objective()
        self.key = self.pkey.hexdigest()

    # -- build ---------------------------------------------------------------------------------
    def _build_grid(self) -> None:
        """The points (the box vertices for region="box"), rate vertices, lams, P's parameters, the
        closed loops there and tau_dot."""
        o = self.o
        points = o.points
        if o.region == Region.BOX:
            self.lower, self.upper = (np.asarray(b, float).reshape(-1) for b in o.box)
            points = np.array(list(itertools.product(*zip(self.lower, self.upper))),
                              dtype=float).reshape(-1, len(self.lower))
        self.points = points = np.atleast_2d(np.asarray(points, float))
        self.s = s = points.shape[1]
        self.rate_vertices = np.asarray(o.rate_vertices, float).reshape(-1, s) if s else np.zeros((1, 0))
        tau_grad = np.zeros(s) if o.tau_grad is None else np.asarray(o.tau_grad, float)
        self.use_Q, self.tdot_fn = _tau_dot_fn(o, s, tau_grad)
        pmask = np.ones(s, bool) if o.p_params is None else np.asarray(o.p_params, bool).reshape(s)
        if not o.affine_P:
            pmask = np.zeros(s, bool)
        self.pidx = [int(j) for j in np.flatnonzero(pmask)]
        self.lams = tuple(float(l) for l in o.lams)
        if o.region == Region.BOX:
            _affine_check(o.system, self.lower, self.upper, self.lams)
        self.systems = {(i, lam): o.system(rho, lam) for i, rho in enumerate(points) for lam in self.lams}
        cl0 = next(iter(self.systems.values()))
        self.d, self.nw, self.nz = cl0.d, cl0.B.shape[1], cl0.C1.shape[0]
        self.perf = self.nw > 0 and self.nz > 0
        self.facs = [_factor_channel(ch, self.d, self.nz, self.nw) for ch in o.channels]

    def _build_variables(self) -> None:
        """The decision vector's layout (P coefficients, Q, R, the Wirtinger blocks, D, gamma), the
        size check, the cvxpy variable and the witness key's header."""
        o, d = self.o, self.d
        spec = [(f"P[{k}]", (d, d), True) for k in range(1 + len(self.pidx))]
        if self.use_Q:
            spec.append(("Q", (d, d), True))
        spec.append(("R", (d, d), True))
        if self.wirt:
            spec += wirtinger_spec(d)
        for k, (_, _, _, r) in enumerate(self.facs):
            spec.append((f"D[{k}]", (r, r), True) if o.multiplier == Multiplier.FULL else (f"D[{k}]", (), False))
        if o.gamma_fixed is None:
            spec.append(("gamma", (), False))
        self.layout = layout = VarLayout(spec)
        n_tau = (1 if o.tau_of is not None else 2) if self.wirt else 1
        check_analysis_size(layout.size, len(self.points) * len(self.rate_vertices) * len(self.lams) * n_tau
                            + len(self.points) + 2, d, self.nw, self.nz,
                            6 * d + self.nw + self.nz if self.wirt else None)  # lmi/size.py
        self.basis = layout.basis_chunks()
        # the problem's own numbers, for the witness store (lmi/witness.py): each LMI is added as it is built
        self.pkey = witness.ProblemKey("analysis", o.form, o.functional, o.region, o.solver, tuple(o.fallback), o.eps,
                                       o.gamma_fixed, layout.size, self.perf, o.fine, spec)
        self.p_floor = o.eps if self.perf else 1.0

    # the blocks at numpy or coefficient-extraction values v (layout.unpack)
    def gam(self, v):
        """gamma in Theta_het, or mu = gamma^2 in the reduced form (the variable "gamma" holds it)."""
        if self.o.gamma_fixed is not None:
            return float(self.o.gamma_fixed) ** (2 if self.reduced else 1)
        return v["gamma"] if self.perf else 0.0

    def Dof(self, v, k):
        Dk = v["D"][k]
        return Dk if self.o.multiplier == Multiplier.FULL else Dk * np.eye(self.facs[k][3])

    def Pof(self, v, rho):
        out = v["P"][0]
        for q, j in enumerate(self.pidx):
            out = out + float(rho[j]) * v["P"][1 + q]
        return out

    def dPof(self, v, rd):
        return sum(float(rd[j]) * v["P"][1 + q] for q, j in enumerate(self.pidx)) + 0 * v["R"]

    def chans_of(self, v, lam):
        return [(Lx, Lz, Rs[lam], ch.dbar, self.Dof(v, k))
                for k, ((Lx, Lz, Rs, _), ch) in enumerate(zip(self.facs, self.o.channels))]

    def taus_at(self, rho):
        """The delays imposed at rho: tau_of(rho), or both ends of [0, tau_bar] (Wirtinger only)."""
        if not self.wirt:
            return (None,)
        return (float(self.o.tau_of(rho)),) if self.o.tau_of is not None else (0.0, float(self.o.tau_bar))

    def theta(self, v, cl, rho, rd, lam, tau=None):
        Q = v["Q"] if self.use_Q else None
        if self.wirt:
            return theta_wirtinger(cl, self.Pof(v, rho), self.dPof(v, rd), Q, v["Q2"], v["R"],
                                   v, v["S"], self.gam(v), tau, self.o.tau_bar, self.tdot_fn(rd))
        f = theta_reduced if self.reduced else theta_blocks
        return f(cl, self.Pof(v, rho), self.dPof(v, rd), Q, v["R"], self.gam(v),
                 self.o.tau_bar, self.tdot_fn(rd), self.chans_of(v, lam))

    def lkf_pos(self, v, rho):
        """The LKF's quadratic part at rho: P(rho), or Pa(rho) for the Wirtinger functional."""
        return wirtinger_pa(self.Pof(v, rho), v) if self.wirt else self.Pof(v, rho)

    def theta_schur(self, v, cl, rho, rd, lam, g):
        """Theta_het at the solution mapped back to its own scale (values v already divided by g)."""
        return theta_blocks(cl, self.Pof(v, rho), self.dPof(v, rd), v["Q"] if self.use_Q else None, v["R"],
                            g if self.perf else 0.0, self.o.tau_bar, self.tdot_fn(rd), self.chans_of(v, lam))

    def add(self, fun, margin, kind="neg"):
        f0, F = lmi_coefficients(fun, self.layout, self.basis)
        self.cons.append(("lmi", f0, F, margin))
        self.lmis.append((kind, fun, margin))
        self.pkey.add(kind, margin, f0, F)

    def _build_lmis(self) -> None:
        """Q, R, (Q2, the reciprocally convex matrix), D > 0; V > 0 and Theta < 0 at every point x
        rate vertex x lam (x tau for the Wirtinger functional)."""
        eps, d = self.eps, self.d
        if self.use_Q:
            self.add(lambda v: -v["Q"], eps)
        self.add(lambda v: -v["R"], eps)
        if self.wirt:
            self.add(lambda v: -v["Q2"], eps)
            self.add(lambda v: -wirtinger_rc(v["R"], v["S"]), eps)  # the reciprocally convex lemma's condition
        for k in range(len(self.facs)):
            self.add(lambda v, k=k: -self.Dof(v, k), eps)
        self.n_lmis = 0
        # V > 0: P(rho) >= p_floor I; for the Wirtinger functional Pa(rho) >= diag(p_floor I, eps I, eps I),
        # so that the normalisation of a stability test (p_floor = 1) does not also force its extra blocks up
        # (which would lose the Jensen LMI it contains: P22 = P33 = I costs terms of order tau_bar)
        shift = np.zeros((3 * d, 3 * d))
        shift[:d, :d] = (self.p_floor - eps) * np.eye(d)
        for i, rho in enumerate(self.points):
            if self.wirt:
                self.add(lambda v, rho=rho: shift - self.lkf_pos(v, rho), eps)
            else:
                self.add(lambda v, rho=rho: -self.lkf_pos(v, rho), self.p_floor)
            for rd in self.rate_vertices:
                for lam in self.lams:
                    cl = self.systems[(i, lam)]
                    for tau in self.taus_at(rho):
                        self.add(lambda v, cl=cl, rho=rho, rd=rd, lam=lam, tau=tau: self.theta(v, cl, rho, rd, lam, tau),
                                 eps)
                        self.n_lmis += 1

    def _build_curvatures(self) -> None:
        """region="box": d^2 Theta / d rho_j^2 >= 0 along each axis P depends on, at both lam ends
        (its structurally zero rows dropped; a zero diagonal forces its row's entries to 0)."""
        o, s = self.o, self.s
        c, h = 0.5 * (self.lower + self.upper), 0.5 * (self.upper - self.lower)
        rd0 = np.zeros(s)
        for j in self.pidx:
            e = np.zeros(s)
            e[j] = h[j]
            for lam in self.lams:
                cls = [o.system(c + e, lam), o.system(c - e, lam), o.system(c, lam)]
                pts3 = [c + e, c - e, c]

                def curv(v, cls=cls, pts3=pts3, lam=lam, hj=h[j]):
                    # tau = tau_of(rho) moves with rho (Theta stays quadratic: tau is affine and
                    # never multiplies P(rho)); with tau free, its rho_j^2 coefficient is tau-free
                    taus = [self.taus_at(r)[0] for r in pts3]
                    f = [self.theta(v, cl, r, rd0, lam, t) for cl, r, t in zip(cls, pts3, taus)]
                    return (f[0] + f[1] - 2 * f[2]) / (2 * hj * hj)  # the rho_j^2 coefficient

                f0, F = lmi_coefficients(curv, self.layout, self.basis)
                self.pkey.add("curvature", j, lam, f0, F)
                m = f0.shape[0]
                Fd = F.toarray().reshape(F.shape[0], m, m)
                live = (np.abs(f0) > 0) | np.any(Fd != 0, axis=0)
                diag_live = np.diag(live)
                rows_live = live.any(axis=1)
                keep = np.flatnonzero(diag_live)
                # rows with a structurally zero diagonal but live off-diagonal entries: PSD forces them to 0
                for i_ in np.flatnonzero(rows_live & ~diag_live):
                    for k_ in np.flatnonzero(live[i_]):
                        if diag_live[k_] or k_ > i_:  # each entry once
                            self.cons.append(("eq", Fd[:, i_, k_], f0[i_, k_]))
                if keep.size:
                    sel = np.ix_(keep, keep)
                    f0k = f0[sel]
                    Fk = Fd[:, keep][:, :, keep].reshape(F.shape[0], -1)
                    self.cons.append(("lmi", -f0k, sparse.csr_matrix(-Fk), 0.0))
                self.curv_funs.append((j, lam, curv, keep))

    def _build_objective(self) -> None:
        """Minimise gamma (mu), or feasibility at gamma_fixed; gamma = 0 for a stability test
        (built into cvxpy by :attr:`prob`)."""
        self.objective = "feasible" if self.o.gamma_fixed is not None else "gamma" if self.perf else "zero gamma"

    @property
    def x(self):
        """The decision vector as a cvxpy variable (created on first use)."""
        if self._x is None:
            import cvxpy as cp  # here, not at the top: a problem answered by its witness does not pay its import

            self._x = cp.Variable(self.layout.size, name="x")
        return self._x

    def objective_row(self) -> np.ndarray:
        """c of minimise c^T x: gamma (the last variable), or 0 for a feasibility problem."""
        c = np.zeros(self.layout.size)
        if self.objective == "gamma":
            c[-1] = 1.0
        return c

    def direct(self):
        """The problem as data (:class:`lpvctrl.lmi.lmisolve.LMIProblem`), the same as :attr:`prob`."""
        from lpvctrl.lmi.lmisolve import LMIProblem

        lp = LMIProblem(self.layout.size)
        for con in self.cons:
            if con[0] == "lmi":
                lp.add_lmi(con[1], con[2], con[3])
            else:
                lp.add_equality(con[1], con[2])
        e_gamma = np.zeros(self.layout.size)
        e_gamma[-1] = 1.0
        if self.objective == "gamma":
            lp.add_linear(e_gamma, 0.0)
        elif self.objective == "zero gamma":
            lp.add_equality(e_gamma, 0.0)
        return lp

    @property
    def prob(self):
        """The problem in cvxpy (:meth:`direct`'s, built on first use)."""
        if self._prob is None:
            self._prob = self.direct().to_cvxpy(self.x, self.objective_row())
        return self._prob

    # -- check a solution ----------------------------------------------------------------------
    def _gamma_of(self, xv: np.ndarray) -> float:
        if self.o.gamma_fixed is not None:
            return float(self.o.gamma_fixed)
        if self.perf:
            return float(np.sqrt(max(xv[-1], 0.0))) if self.reduced else float(xv[-1])
        return float("nan")

    def evaluate(self, rep: SolveReport, x: np.ndarray) -> AnalysisResult:
        """The solution at x, every imposed LMI re-checked by numpy eigenvalues; with the
        reduced form the LKF is mapped back to the scale of Theta_het (divided by gamma) and
        Theta_het is evaluated at every imposed point as well."""
        layout, d = self.layout, self.d
        xv = np.array(x, float)
        vb = layout.unpack(xv[None])
        worst = -np.inf
        for kind, fun, _ in self.lmis:
            M = fun(vb)[0]
            worst = max(worst, float(np.linalg.eigvalsh(0.5 * (M + M.T))[-1]))
        g = self._gamma_of(xv)
        scale = g if (self.reduced and self.perf) else 1.0
        xs = xv / scale
        if self.o.gamma_fixed is None:
            xs[-1] = g if self.perf else 0.0
        v = layout.unpack(xs)
        vs = layout.unpack(xs[None])
        schur_worst = worst
        if self.reduced:
            schur_worst = -np.inf
            for i, rho in enumerate(self.points):
                for rd in self.rate_vertices:
                    for lam in self.lams:
                        M = self.theta_schur(vs, self.systems[(i, lam)], rho, rd, lam, g)[0]
                        schur_worst = max(schur_worst, float(np.linalg.eigvalsh(0.5 * (M + M.T))[-1]))
        Pfull = [v["P"][0]] + [np.zeros((d, d)) for _ in range(self.s)]
        for q, j in enumerate(self.pidx):
            Pfull[1 + j] = v["P"][1 + q]
        res = AnalysisResult(
            gamma=g if self.perf else float("nan"),
            P=Pfull, Q=v["Q"] if self.use_Q else np.zeros((d, d)), R=v["R"], report=rep, n_lmis=self.n_lmis,
            points=self.points, D=[np.asarray(self.Dof(vs, k))[0] for k in range(len(self.facs))],
            region=self.region, max_eig=worst, x=xv, form=self.o.form, schur_max_eig=schur_worst,
            extra={k: v[k] for k in WIRTINGER_KEYS} if self.wirt else {},
            functional=self.o.functional,
        )
        if self.region == Region.BOX:
            self._box_bound(res, vb, worst)
        return res

    def _box_bound(self, res: AnalysisResult, vb, worst: float) -> None:
        """The solver-free bound on Theta over the box: the vertex maximum plus the negative
        curvature times the squared half widths."""
        eta = {}
        for j, lam, curv, keep in self.curv_funs:
            M = curv(vb)[0]
            mn = float(np.linalg.eigvalsh(0.5 * (M + M.T))[0]) if M.size else 0.0
            eta[j] = min(eta.get(j, np.inf), mn)
            res.curvature_min_eig[f"{j}@{lam:g}"] = mn
        h = 0.5 * (self.upper - self.lower)
        # every imposed LMI lives at the vertices: worst is their max eig
        res.box_bound = worst + sum(max(0.0, -e) * h[j] ** 2 for j, e in eta.items())

    def valid(self, r: AnalysisResult) -> bool:
        return r.max_eig < 0 and r.schur_max_eig < 0 and (self.region != Region.BOX or r.box_bound < 0)

    def _fine_grid(self, res: AnalysisResult) -> None:
        """region="box": the sanity check between the vertices, Theta (and P > 0) on a fine grid."""
        o = self.o
        vb = self.layout.unpack(res.x[None])
        axes = [np.linspace(lo, hi, o.fine) for lo, hi in zip(self.lower, self.upper)]
        fw = -np.inf
        nf = 0
        for rho in itertools.product(*axes):
            rho = np.array(rho)
            P = self.lkf_pos(vb, rho)[0]
            fw = max(fw, float(-np.linalg.eigvalsh(P)[0]))
            for lam in self.lams:
                cl = o.system(rho, lam)
                for rd in self.rate_vertices:
                    for tau in self.taus_at(rho):
                        M = self.theta(vb, cl, rho, rd, lam, tau)[0]
                        fw = max(fw, float(np.linalg.eigvalsh(0.5 * (M + M.T))[-1]))
                        nf += 1
        res.fine_max_eig, res.fine_points = fw, nf

    def finish(self, res: AnalysisResult, store: bool = False) -> AnalysisResult:
        """The fine-grid sanity check between the vertices (region="box"), the time, and the
        witness kept for this problem (a solved one that passed every check)."""
        if self.region == Region.BOX:
            self._fine_grid(res)
        res.seconds = time.perf_counter() - self.t_start
        if store and res.holds:  # numerically verified; what the solver said travels with it
            witness.store(self.key, res.x, res.report.solver, res.report.status, res.report.inaccurate)
        elif store and self.reduced and not res.holds:
            witness.mark_failed(self.key)  # the caller falls back to Theta_het; next time at once
        return res

    # -- solve ---------------------------------------------------------------------------------
    def from_witness(self) -> AnalysisResult | None:
        """This very problem solved before: its stored witness re-checked in full (None: no
        witness, or one that fails a check)."""
        known = witness.lookup(self.key, self.layout.size)
        if known is None:
            return None
        r = self.evaluate(SolveReport(solver="witness", status=f"{known.solver} {known.status}, witness re-checked",
                                      inaccurate=known.inaccurate, solve_time=0.0, compile_time=0.0,
                                      objective=float(known.x[-1])), known.x)
        if self.valid(r):
            r = self.finish(r)
            if r.holds:
                return r
        return None

    def solve(self) -> tuple[AnalysisResult, list[AnalysisResult]]:
        """(the best solution, every solution found): the solver, then on an inaccurate or crashed
        solve the fallback solvers on the same problem; the smallest numerically valid gamma is
        kept (Clarabel stalls on some of these problems: on the unicycle with Q = 0 it stops at 0.44
        where SDPA finds 0.22, both re-checked by numpy). Raises Infeasible."""
        from lpvctrl.lmi.solvers import available_solvers

        o, key, reduced = self.o, self.key, self.reduced
        if reduced and witness.failed(key):
            # the reduced form of this very problem gave no valid certificate before (its scaling defeats
            # the solvers on large gains): the caller solves Theta_het, as it did then
            raise Infeasible(f"{o.label}: the reduced form failed on this problem before", status="solver_error")
        fallback = [f for f in o.fallback if f.upper() in available_solvers() and f.upper() != o.solver.upper()]
        tried = []
        for k, sv in enumerate([o.solver, *fallback]):
            try:
                if sv.upper() in DIRECT_SOLVERS:  # the LMIs as data, no cvxpy (lmisolve.LMIProblem.solve_sdpa)
                    xv, report = self.direct().solve_sdpa(self.objective_row(), label=o.label, progress=o.progress)
                else:
                    report = solve(self.prob, sv, progress=o.progress, label=o.label)
                    xv = self.x.value
                r = self.evaluate(report, xv)
            except Infeasible as exc:
                # the fallbacks retry an inaccurate or crashed solve (Clarabel raises near the
                # feasibility boundary), not one the solver reports infeasible
                if k == 0 and (exc.status != "solver_error" or not fallback):
                    if reduced:
                        witness.mark_failed(key)
                    raise
                continue
            tried.append(r)
            if self.valid(r) and not r.report.inaccurate:
                break
        if not tried and reduced:
            witness.mark_failed(key)
        if not tried and fallback:
            raise Infeasible(f"{o.label}: {o.solver} crashed and every fallback ({fallback}) reports the LMIs "
                             "infeasible or crashed", status="solver_error")
        if not tried:
            raise Infeasible(f"{o.label}: every solver ({[o.solver, *fallback]}) reports the LMIs infeasible")
        good = [r for r in tried if self.valid(r)]
        res = min(good, key=lambda r: r.gamma if self.perf else 0.0) if good else tried[0]
        return res, tried

    def wants_larger_margin(self, tried: list[AnalysisResult]) -> bool:
        """region="box" with a solution whose curvature holds only to solver accuracy, which the
        vertex margin does not absorb: solve again with a ten times larger margin."""
        return self.region == Region.BOX and any(not self.valid(r) for r in tried) and self.eps < 1e-5


def _solve_margins(o: _Options) -> AnalysisResult:
    """One form: the problem at margin eps, and (region="box", see
    :meth:`_AnalysisProblem.wants_larger_margin`) again at 10 eps, 100 eps ... while that is
    wanted; walking back, a larger-margin certificate replaces a smaller-margin solution when it
    is valid there too and not worse (it satisfies the smaller margins as well, so it is stored
    under that problem's witness key too). Infeasible at the first margin is raised; at a larger
    one it ends the retries."""
    levels: list[tuple[_AnalysisProblem, AnalysisResult]] = []
    final: AnalysisResult | None = None
    while True:
        try:
            pb = _AnalysisProblem(o, time.perf_counter())
            known = pb.from_witness()
            if known is not None:
                final = known
                break
            res, tried = pb.solve()
        except Infeasible:
            if not levels:
                raise
            break  # the larger margin has no certificate: keep the smaller one's solution
        if not pb.wants_larger_margin(tried):
            final = pb.finish(res, store=True)
            break
        levels.append((pb, res))
        o = replace(o, eps=10 * o.eps)
    for pb, res in reversed(levels):
        again = final
        if again is not None and pb.valid(again) and (not pb.valid(res) or again.gamma < res.gamma):
            again.seconds += time.perf_counter() - pb.t_start
            if again.holds:  # it satisfies this problem's (smaller) margins too
                witness.store(pb.key, again.x, again.report.solver, again.report.status, again.report.inaccurate)
        else:
            final = pb.finish(res, store=True)
    return final


def _solve_forms(o: _Options) -> AnalysisResult:
    """form="reduced": the reduced form first and, if it gives no valid certificate (a solver
    failure or a failed numpy re-check), Theta_het; "reduced-only" and "schur": that form alone.

    At a point the reduced form is the same condition (on a grid both give one gamma), but its
    scaling (LKF x gamma, mu = gamma^2) can defeat the solvers where gamma or the gains are large
    (the published VTOL gains, gamma 10.5: SDPA reports it infeasible, Clarabel breaks down). On
    the whole box the two are different sufficient conditions: the reduced form's blocks are
    quadratic in rho (tb^2 Ar^T R Ar, Cr^T Cr) where Theta_het's are affine, so the vertex and
    curvature conditions differ (tests/data/toy_delay.toml: 1.3049 reduced, 1.3704 Theta_het;
    equal on the unicycle). Either is a valid certificate; the first that holds is returned."""
    if o.form != Form.REDUCED:
        return _solve_margins(replace(o, form=Form.REDUCED if o.form == Form.REDUCED_ONLY else o.form))
    t_start = time.perf_counter()
    r = None
    for form in (Form.REDUCED, Form.SCHUR):
        try:
            r = _solve_margins(replace(o, form=form))
        except SolverFailed:
            if form == Form.SCHUR:
                raise
            r = None
        if r is not None and r.holds:
            break
    r.seconds = time.perf_counter() - t_start
    return r


def analyze(
    system: Callable[[np.ndarray, float], ClosedLoop],
    points: np.ndarray | None,
    rate_vertices: np.ndarray,
    lams: Sequence[float],
    tau_bar: float,
    tau_grad: np.ndarray | None = None,
    *,
    affine_P: bool = True,
    p_params: Sequence[bool] | None = None,
    delay_rate="grad",
    tau_dot: Callable[[np.ndarray], float] | None = None,
    channels: Sequence[Channel] = (),
    multiplier: str = "full",
    region: str = "grid",
    box: tuple | None = None,
    fine: int = 9,
    gamma_fixed: float | None = None,
    eps: float = 1e-7,
    form: str = "reduced",
    functional: str = "jensen",
    tau_of: Callable[[np.ndarray], float] | None = None,
    solver: str = CERTIFY_SOLVER,
    fallback: Sequence[str] = ("SDPA",),
    progress: bool = False,
    label: str = "analysis",
) -> AnalysisResult:
    """Minimise gamma subject to Theta < 0 (module docstring) on points (K, s) x rate_vertices
    (R, s) x lams, or with region="box" on the whole box ``box = (lower, upper)``.

    system(rho, lam) -> ClosedLoop. tau_grad (s,): d tau / d rho (zero: constant delay), used
    when delay_rate="grad" (or pass tau_dot(rho_dot) directly). p_params (s,) bool: the
    parameters P depends on (default all when affine_P, none otherwise). gamma_fixed: a
    feasibility test at that gamma instead of minimising. With no performance channel
    (nw = nz = 0) this is a stability test and gamma is nan (P >= I then normalises).
    form: "reduced" (default) imposes :func:`theta_reduced` (the z and s blocks eliminated, the
    LKF scaled by gamma, mu = gamma^2 minimised) and, if that gives no valid certificate (a solver
    failure or a numpy re-check that fails), Theta_het; "reduced-only" never falls back; "schur"
    imposes Theta_het itself. Both are the same condition; the returned P, Q, R, D are always in the scale of Theta_het, and with
    "reduced" Theta_het is re-evaluated by numpy at the imposed points as a second check
    (``schur_max_eig``, which must be negative too).
    functional: "jensen" (Theta_het / its reduced form, above) or "wirtinger"
    (:func:`theta_wirtinger`: the augmented functional with Wirtinger's inequality and the
    reciprocally convex lemma; no reduced form, no mismatch channels, delay_rate "grad" or
    tau_dot; the returned ``extra`` holds Q2, S and Pa's blocks). tau_of(rho): the delay at rho
    (affine in rho, as the plant's); None: tau anywhere in [0, tau_bar], imposed at both ends
    (the LMI is affine in tau). Only "wirtinger" uses tau itself.
    Raises Infeasible when no certificate exists.

    The steps are those of :class:`_AnalysisProblem` (build, solve, evaluate, finish); the
    retries are :func:`_solve_forms` (reduced form -> Theta_het) and :func:`_solve_margins`
    (region="box": a ten times larger margin).
    """
    o = _Options(system, points, rate_vertices, lams, tau_bar, tau_grad, affine_P, p_params, delay_rate, tau_dot,
                 channels, multiplier, region, box, fine, gamma_fixed, eps, form, functional, tau_of, solver,
                 fallback, progress, label)
    return _solve_forms(o.checked())


def certificate_points(box, synthesis_points_per_axis: int | Sequence[int], factor: int = 4) -> np.ndarray:
    """A grid at least ``factor`` times finer than a synthesis grid with k points per axis."""
    ks = np.broadcast_to(np.asarray(synthesis_points_per_axis), (box.s,))
    return box.grid(tuple(int(factor * (k - 1) + 1) for k in ks))


def analyze_controller(plant, ctrl, points: np.ndarray | None = None, *, region: str = "grid",
                       delay_rate="grad", mismatch=None, controller_rho: str = "own", multiplier: str = "full",
                       gamma_fixed: float | None = None, solver: str = CERTIFY_SOLVER, eps: float = 1e-7,
                       fallback: Sequence[str] = ("SDPA",), progress: bool = False,
                       form: str = "reduced", functional: str = "jensen") -> AnalysisResult:
    """The analysis LMI for a controller on ``plant``: at points (K, s) (region="grid") or on the
    whole box (region="box"), all rate vertices, lam at both ends, with the options of
    :func:`analyze` (module docstring). mismatch: dbar (s,) per parameter, or None.
    P depends only on the parameters with a finite rate bound (MATH §9.2). functional="wirtinger":
    the augmented functional (:func:`theta_wirtinger`) with tau = the plant's tau(rho)."""
    from lpvctrl.model.modal import closed_loop

    ctrl.check_plant(plant)
    a = AnalysisOptions(delay_rate=delay_rate, mismatch=mismatch, controller_rho=controller_rho, region=region,
                        multiplier=multiplier, functional=functional, form=form).check_plant(plant)
    tdot = a.delay_rate.tau_dot(plant.delay, plant.box)
    chans = mismatch_channels(plant, ctrl, a.mismatch, a.controller_rho) if a.mismatch is not None else []
    if a.region == Region.GRID and points is None:
        raise ValueError("analyze_controller: region='grid' needs points")
    what = f"{len(points)} points" if a.region == Region.GRID else "the whole box"
    return analyze(
        lambda rho, lam: closed_loop(plant, ctrl.at(rho), rho, lam),
        points, plant.box.rate_vertices(), tuple(dict.fromkeys(plant.lam_range)),
        plant.delay.tau_bar, plant.delay.grad, p_params=plant.box.bounded, delay_rate=a.delay_rate,
        tau_dot=None if a.delay_rate.is_any else tdot, channels=chans, multiplier=a.multiplier, region=a.region,
        box=(plant.box.lower, plant.box.upper), gamma_fixed=gamma_fixed, eps=eps, solver=solver,
        fallback=fallback, progress=progress, label=f"analysis on {what}", form=a.form,
        functional=a.functional, tau_of=plant.delay.tau,
    )


def largest_mismatch(plant, ctrl, direction, gamma: float, *, rtol: float = 0.01, region: str = "box",
                     points=None, **kw) -> tuple[float, list[tuple[float, float | None]]]:
    """The largest scale t such that the mismatch t * direction (s,) is certified at gamma.

    gamma(t dbar) is non-decreasing in t (a certificate for dbar holds for any smaller one), so
    bisection on t is exact up to rtol: doubling from t = 1 until gamma(t) > gamma or infeasible,
    then halving the bracket. Returns (t, [(t, gamma(t) or None if infeasible), ...]).
    """
    direction = np.asarray(direction, float)
    trail: list = []

    def g_at(t):
        try:
            r = analyze_controller(plant, ctrl, points, region=region, mismatch=t * direction, **kw)
            g = r.gamma if r.max_eig < 0 else None
        except Infeasible:
            g = None
        trail.append((float(t), g))
        return g

    ok = lambda t: (g := g_at(t)) is not None and g <= gamma  # noqa: E731
    lo, hi = 0.0, 1.0
    while ok(hi):
        lo, hi = hi, 2 * hi
        if hi > 1e6:
            return float("inf"), trail
    while hi - lo > rtol * max(hi, 1e-12):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo, trail


def max_delay(A, Ad, *, lo: float = 0.0, hi: float = 10.0, tol: float = 1e-3,
              solver: str = CERTIFY_SOLVER, eps: float = 1e-6, delay_rate="grad", functional: str = "jensen") -> float:
    """Largest delay tau for which x' = A x + Ad x(t - tau) is certified stable by the LMI.

    Bisection on tau_bar; delay_rate "grad" here means a constant delay (tau_dot = 0), "any" a
    delay of any rate in [0, tau_bar] (Q = 0), a float d: |tau_dot| <= d. A (d, d), Ad (d, d).
    Returns the largest certified value found (lo if even lo fails; hi itself when hi is certified:
    the search's end, the margin may be larger). The LMI is conservative:
    the true delay margin may be larger. functional: "jensen" or "wirtinger" (:func:`analyze`;
    the Wirtinger LMI is imposed at tau = 0 and tau = tau_bar: any delay in between).
    """
    from lpvctrl.model.modal import open_loop_delay_system

    cl = open_loop_delay_system(A, Ad)

    def ok(tau: float) -> bool:
        try:
            res = analyze(lambda rho, lam: cl, np.zeros((1, 0)), np.zeros((1, 0)), (0.0,), tau, solver=solver, eps=eps,
                          delay_rate=delay_rate, functional=functional)
        except Infeasible:
            return False
        return not res.report.inaccurate and res.max_eig < 0  # a feasibility claim must be accurate to count

    if not ok(lo):
        return lo
    if ok(hi):  # certified at the end of the search: say so rather than a value just below it
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo
