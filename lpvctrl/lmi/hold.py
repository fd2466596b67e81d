"""The controller's zero-order hold of u as a second delay, on the whole box (MATH §9.5, last item).

Each agent's controller computes, at its ticks t_k (every T_c, all agents on one clock), its
output u = Ca x_k + Cb (neighbour term) + Da y and the inputs of its state equation (Ba y and
the neighbour term), and holds them until the next tick; its state x_k itself evolves in
continuous time under Ma (this is what :func:`sim.closedloop.simulate` does). Per mode, with
tau_2(t) = t - t_k in [0, T_c) (the hold, common to every agent: the network stays
decomposable) and tau_1(t) in [0, tau_bar] the age of the neighbour sample in use (which
already counts the hold),

    xi' = Ac xi + A2 xi(t - tau_1) + Ah xi(t - tau_2) + B w,   z = Cc xi + C2 xi(t - tau_1) + Ch xi(t - tau_2) + D w,

    Ac = [[A, 0], [0, Ma]]            the unheld part (plant and controller state)
    Ah = [[B2 Da C21, B2 Ca], [Ba C21, 0]]   the held local feedback
    A2, C2, B, D: as in MATH §2 (the neighbour term, delayed and held)
    Cc = [C11, 0],  Ch = [D12 Da C21, D12 Ca]

(Ac + Ah, Cc + Ch are MATH §2's A1, C1.) The disturbance is taken unheld (it enters y only
through D21, the VTOL's sensor noise, which the physics runs do not inject).

Functional (Q = 0, MATH §9.1, one Jensen term per delay):
    V = xi^T P(rho) xi + sum_i t_i int_{-t_i}^0 int_{t+s}^t xi'^T R_i xi',   t_1 = tau_bar, t_2 = T_c.
Jensen gives -t_i int_{t-t_i}^t xi'^T R_i xi' <= -(xi - xi_i)^T R_i (xi - xi_i) for ANY
tau_i(t) in [0, t_i] (no rate used: the sawtooth of a hold, lost packets), so with
nu = [eta = xi'; xi; xi_1; xi_2; w; p_1..p_m]

    V' + |z|^2 / gamma - gamma |w|^2 <= nu^T Omega nu + |Cz nu|^2 / gamma  on  H nu = 0,
    Omega = [[t1^2 R1 + t2^2 R2, P, 0, 0, 0],
             [P, P' - R1 - R2, R1, R2, 0],
             [0, R1, -R1, 0, 0],
             [0, R2, 0, -R2, 0],
             [0, 0, 0, 0, -gamma I]]   (and -D_j on each p_j)
    H = [-I, Ac, A2, Ah, B, Lx_1..Lx_m],  Cz = [0, Cc, C2, Ch, D, Lz_1..Lz_m].

Plant-side scheduling mismatch (MATH §9.3, controllers on the common rho_bar, each plant on
rho_i = rho_bar + delta_i, |delta_ij| <= dbar_j, any rate): p_j = (Delta_j (x) I) q_j enters
the selected plant rows of xi' and z (selector S_j = [Lx_j; Lz_j]) and q_j = S_j^T G_j
[xi; xi_1; xi_2; w], G_j the rho_j coefficient of the plant's part of the split loop. With a
full D_j > 0 the S-procedure term dbar_j^2 q_j^T D_j q_j - p_j^T D_j p_j is non-negative summed
over the modes (the argument of :mod:`lpvctrl.lmi.analysis`).

Model error (MATH §9.3's S-procedure, per agent): agent i's plant departs from its LPV model by
p_i = Delta_i q_i with ||Delta_i|| <= eps (any time variation, any structure: a nonlinear error
with |p_i(t)| <= eps |q_i(t)| is one), q_i = (x_i, u_i) and p_i entering the selected plant state
rows (``on = "state"``), or q_i = u_i and p_i added to u_i (``on = "input"``: through B2). The
network error is block diagonal, so |p|^2 <= eps^2 |q|^2 summed over the agents and hence over
the modes (U orthogonal): the S-procedure term d (eps^2 |q|^2 - |p|^2) >= 0 is added with one
scalar d > 0. Only the scalar is valid: a full D would need Delta_i^T D Delta_i <= eps^2 D for
every unstructured Delta_i, which forces D = d I (the full-block multiplier of the mismatch
channels is valid because there Delta_j (x) I is a scalar per agent times I). It is a row of
W like a mismatch channel: columns p (-d I on the diagonal, E in H) and the Schur row
[eps d Qm, ..., -d I] with Qm the map nu -> q (q's u part is the held controller output
[Da C21, Ca] xi_2 + [Da C22, lam Cb] xi_1 + Da D21 w, linear in the gains for fixed d).

Finsler's lemma with a constant multiplier G ((4d + nw + sum r_j) x d) and Schur complements
give the sufficient LMI

    W = [[Omega + He(G H), Cz^T, dbar_j Qj^T D_j], [Cz, -gamma I, 0], [D_j Qj dbar_j, 0, -D_j]] < 0,
    Qj = [0, S_j^T G_j, 0] (q_j as a function of nu).

W is multi-affine in (rho, rho_dot, lam) when the split loop is affine in rho (checked:
:func:`check_split_affine`), so imposed at the box vertices x rate vertices x {lam_min,
lam_max} it holds on the whole box, with no gridding and no curvature condition. It is affine
in (P, R1, R2, G, D, gamma) for a fixed controller (the certificate, :func:`hold_analysis`) and
in (controller, P, R1, R2, gamma) for fixed G and D (the controller step of
:func:`hold_vk`, which is how a controller is synthesised for the hold). With t2 = 0 and Ah
merged into Ac it is the Q = 0 lifted LMI of :mod:`lpvctrl.lmi.lifted` (tested).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from lpvctrl.lmi.affine import VarLayout, bblock, lmi_coefficients, tr
from lpvctrl.lmi.lifted import gain_spec, gains_from
from lpvctrl.model.controller import GAIN_KEYS, Controller
from lpvctrl.model.plantopts import ModelError

__all__ = ["split_loop", "hold_channels", "hold_lmi", "check_split_affine", "HoldAnalysis", "hold_analysis",
           "hold_vk", "HoldVK", "ModelError", "model_error_channel", "analysis_shape"]


def _affine_eval(coefs, rho):
    out = coefs[0]
    for r, c in zip(rho, coefs[1:]):
        out = out + float(r) * c
    return out


def split_loop(md: dict, g: dict, lam: float) -> tuple:
    """(Ac, A2, Ah, B, Cc, C2, Ch, D) of the module docstring from the modal plant data ``md``
    (``plant.modal(rho, lam)``) and gains ``g`` (each (p, q) or batched (B, p, q))."""
    B2, C21, C22, D21, D12 = md["B2"], md["C21"], md["C22"], md["D21"], md["D12"]
    Ma, Mb, Ba, Ca, Cb, Da = (g[k] for k in GAIN_KEYS)
    n = md["A1"].shape[0]
    Zn = np.zeros((n, n)) + 0 * Ma
    Ac = bblock([[md["A1"] + 0 * Ma, Zn], [Zn, Ma]])
    Ah = bblock([[B2 @ Da @ C21, B2 @ Ca], [Ba @ C21, Zn]])
    A2 = bblock([[md["A2"] + B2 @ Da @ C22, lam * (B2 @ Cb)], [Ba @ C22, lam * Mb]])
    B = bblock([[md["B1"] + B2 @ Da @ D21], [Ba @ D21]])
    Cc = bblock([[md["C11"] + 0 * (D12 @ Ca), np.zeros((md["C11"].shape[0], n)) + 0 * (D12 @ Ca)]])
    Ch = bblock([[D12 @ Da @ C21, D12 @ Ca]])
    C2 = bblock([[md["C12"] + D12 @ Da @ C22, lam * (D12 @ Cb)]])
    D = md["D11"] + D12 @ Da @ D21
    return Ac, A2, Ah, B, Cc, C2, Ch, D


@dataclass(frozen=True)
class HoldChannel:
    """Plant-side mismatch on parameter ``param``: bound dbar, selector rows (into [xi'; z]) of
    the plant rows that depend on it."""

    param: int
    dbar: float
    rows: np.ndarray  # indices into the d + nz rows of [xi'; z]


def hold_channels(plant, mismatch) -> list[HoldChannel]:
    """One channel per parameter with dbar_j > 0: the plant rows (state and performance) whose
    modal data depend on rho_j (found by differencing, at both lam ends)."""
    if mismatch is None:
        return []
    dbar = np.asarray(mismatch, float).reshape(-1)
    if dbar.shape != (plant.s,) or np.any(~np.isfinite(dbar)) or np.any(dbar < 0):
        raise ValueError(f"mismatch: expected {plant.s} finite bounds >= 0 (one per parameter {list(plant.params)}), "
                         f"got {np.asarray(mismatch).tolist()}")
    n, nz = plant.n, plant.nz
    c = 0.5 * (plant.box.lower + plant.box.upper)
    out = []
    for j in np.flatnonzero(dbar > 0):
        e = np.zeros(plant.s)
        e[j] = 1.0
        live_x = np.zeros(n, bool)
        live_z = np.zeros(nz, bool)
        for lam in dict.fromkeys(plant.lam_range):
            m0, m1 = plant.modal(c, lam), plant.modal(c + e, lam)
            for k in ("A1", "A2", "B1", "B2"):
                live_x |= np.any(m1[k] != m0[k], axis=1)
            for k in ("C11", "C12", "D11", "D12"):
                live_z |= np.any(m1[k] != m0[k], axis=1)
        d = 2 * n
        rows = np.concatenate([np.flatnonzero(live_x), d + np.flatnonzero(live_z)])
        if rows.size:
            out.append(HoldChannel(int(j), float(dbar[j]), rows))
    return out


@dataclass(frozen=True)
class _MEChannel:
    eps: float
    on: str
    rows: np.ndarray  # plant state rows p enters (on = "state")
    rp: int
    rq: int


def model_error_channel(plant, model_error) -> "_MEChannel | None":
    """The channel of a :class:`ModelError` (or its dict) on ``plant``; None without one or with size 0
    (the certificate is then the one without the channel)."""
    me = ModelError.from_any(model_error)
    if me is None or me.size == 0:
        return None
    n = plant.n
    if me.on == "state":
        rows = np.arange(n) if me.rows is None else np.asarray(me.rows, int)
        if np.any(rows >= n):
            raise ValueError(f"model_error.rows: expected state indices < n = {n}, got {list(me.rows)}")
        return _MEChannel(float(me.size), "state", rows, int(rows.size), n + plant.nu)
    return _MEChannel(float(me.size), "input", np.arange(0), plant.nu, plant.nu)


def _check_common_plant(plant) -> None:
    md = plant.modal(plant.box.lower, plant.lam_range[0])
    if np.any(md["C22"] != 0):
        raise ValueError(f"plant {plant.name!r}: a delayed measurement (C22 != 0) is not supported with a hold "
                         "(its age would differ from the exchange's)")


def hold_lmi(plant, rho, rho_dot, lam, gains: dict, P: list, R1, R2, G, gamma, hold: float, chans=(), D=(),
             tau_bar: float | None = None, me: "_MEChannel | None" = None, dm=None):
    """W(rho, rho_dot, lam) of the module docstring. gains: GAIN_KEYS -> s + 1 coefficient
    arrays; P: s + 1 (d, d); G (4d + nw + sum r (+ rp), d); D: one (r_j, r_j) per channel; me,
    dm: the model-error channel and its scalar multiplier (1, 1); any of them may carry a
    leading batch axis."""
    md = plant.modal(rho, lam)
    g = {k: _affine_eval(gains[k], rho) for k in GAIN_KEYS}
    Ac, A2, Ah, B, Cc, C2, Ch, Dd = split_loop(md, g, lam)
    d, nw, nz = 2 * plant.n, plant.nw, plant.nz
    t1 = float(plant.delay.tau_bar if tau_bar is None else tau_bar)
    t2 = float(hold)
    Pr = _affine_eval(P, rho)
    dP = sum(float(q) * Pj for q, Pj in zip(rho_dot, P[1:])) + 0 * P[0]
    gam = np.asarray(gamma)
    if gam.ndim:
        gam = gam.reshape(-1, 1, 1)
    rs = [len(ch.rows) for ch in chans]
    rp = me.rp if me is not None else 0
    N = 4 * d + nw + sum(rs) + rp
    eye = np.eye(N)
    E = [eye[k * d:(k + 1) * d] for k in range(4)]  # eta, xi, xi_1, xi_2
    Ew = eye[4 * d:4 * d + nw]
    off = 4 * d + nw
    Ep = []
    for r in rs:
        Ep.append(eye[off:off + r])
        off += r
    Ee, Ex, E1, E2 = E
    Om = (tr(Ee) @ (t1 ** 2 * R1 + t2 ** 2 * R2) @ Ee + tr(Ee) @ Pr @ Ex + tr(Ex) @ Pr @ Ee
          + tr(Ex) @ (dP - R1 - R2) @ Ex + tr(Ex) @ R1 @ E1 + tr(E1) @ R1 @ Ex - tr(E1) @ R1 @ E1
          + tr(Ex) @ R2 @ E2 + tr(E2) @ R2 @ Ex - tr(E2) @ R2 @ E2 - gam * (tr(Ew) @ Ew))
    H = -Ee + Ac @ Ex + A2 @ E1 + Ah @ E2 + B @ Ew
    Cz = Cc @ Ex + C2 @ E1 + Ch @ E2 + Dd @ Ew
    qs = []
    if chans:
        # the plant-side rho_j coefficient of the split loop (controllers on rho_bar: gains at rho)
        blocks0 = split_loop(md, g, lam)
        for ch, Ej, Dj in zip(chans, Ep, D):
            e = np.zeros(plant.s)
            e[ch.param] = 1.0
            blocks1 = split_loop(plant.modal(np.asarray(rho, float) + e, lam), g, lam)
            dAc, dA2, dAh, dB, dCc, dC2, dCh, dD = (b1 - b0 for b1, b0 in zip(blocks1, blocks0))
            Gx = dAc @ Ex + dA2 @ E1 + dAh @ E2 + dB @ Ew  # (d, N)
            Gz = dCc @ Ex + dC2 @ E1 + dCh @ E2 + dD @ Ew  # (nz, N)
            Gfull = np.concatenate([Gx, Gz], axis=-2)
            Qj = Gfull[..., ch.rows, :]  # (r, N)
            S = np.eye(d + nz)[:, ch.rows]  # (d + nz, r): where p_j enters
            H = H + S[:d] @ Ej
            Cz = Cz + S[d:] @ Ej
            Om = Om - tr(Ej) @ Dj @ Ej
            qs.append(ch.dbar * (Dj @ Qj))
    if me is not None:  # the model error: p enters, q = (x, u) or u leaves (module docstring)
        Em = eye[off:off + rp]
        n = plant.n
        Da, Ca, Cb = g["Da"], g["Ca"], g["Cb"]
        # the held u in nu: [Da C21, Ca] xi_2 + [Da C22, lam Cb] xi_1 + Da D21 w  (nu, N)
        u_map = (bblock([[Da @ md["C21"], Ca]]) @ E2 + bblock([[Da @ md["C22"], lam * Cb]]) @ E1
                 + (Da @ md["D21"]) @ Ew)
        if me.on == "state":
            H = H + np.eye(d)[:, me.rows] @ Em
            q = bblock([[np.eye(n, d) @ Ex], [u_map]])
        else:
            H = H + bblock([[md["B2"]], [np.zeros((n, plant.nu))]]) @ Em
            q = u_map
        Om = Om - dm * (tr(Em) @ Em)
        qs.append(me.eps * dm * q)
        rs = rs + [me.rq]
    GH = G @ H
    top = Om + GH + tr(GH)
    rows = [[top, tr(Cz)] + [tr(q) for q in qs]]
    bsz = np.shape(top)[:-2]
    rows.append([Cz, -gam * np.eye(nz) + np.zeros(bsz + (nz, nz))]
                + [np.zeros(bsz + (nz, r)) for r in rs])
    mult = list(D) + ([dm * np.eye(me.rq)] if me is not None else [])
    for k, (q, r) in enumerate(zip(qs, rs)):
        row = [q, np.zeros(bsz + (r, nz))]
        for i in range(len(rs)):
            row.append(-mult[k] + np.zeros(bsz + (r, r)) if i == k else np.zeros(bsz + (r, rs[i])))
        rows.append(row)
    return bblock(rows)


def check_split_affine(plant, ctrl: Controller, tol: float = 1e-9) -> float:
    """Largest relative deviation from affinity of the split loop along any parameter axis (at
    every vertex, lam at both ends); ValueError above ``tol``: the vertices would not cover the box."""
    gains = {k: [np.asarray(c) for c in ctrl.gains[k]] for k in GAIN_KEYS}
    lo, hi = plant.box.lower, plant.box.upper
    worst = 0.0
    for rho in plant.box.vertices():
        for j in range(plant.s):
            a, b = rho.copy(), rho.copy()
            a[j], b[j] = lo[j], hi[j]
            m = 0.5 * (a + b)
            for lam in dict.fromkeys(plant.lam_range):
                blk = [split_loop(plant.modal(r, lam), {k: _affine_eval(gains[k], r) for k in GAIN_KEYS}, lam)
                       for r in (a, m, b)]
                for xa, xm, xb in zip(*blk):
                    scale = max(1.0, float(np.abs(xa).max(initial=0)), float(np.abs(xb).max(initial=0)))
                    worst = max(worst, float(np.abs(xm - 0.5 * (xa + xb)).max(initial=0)) / scale)
    if worst > tol:
        raise ValueError(f"plant {plant.name!r}: the held closed loop is not affine along a parameter axis "
                         f"(relative deviation {worst:.2e}): the vertex certificate does not cover the box")
    return worst


# --------------------------------------------------------------------------------------------
def _lkf_spec(plant, n_ch_rows, include_G: bool, include_D: bool, me=None):
    d, s, nw = 2 * plant.n, plant.s, plant.nw
    bounded = np.isfinite(plant.box.rate)
    spec = [("P[0]", (d, d), True)] + [(f"P[{1 + q}]", (d, d), True) for q in range(int(bounded.sum()))]
    spec += [("R1", (d, d), True), ("R2", (d, d), True)]
    if include_D:
        spec += [(f"D[{k}]", (r, r), True) for k, r in enumerate(n_ch_rows)]
        if me is not None:
            spec.append(("dm", (1, 1), True))
    if include_G:
        spec.append(("G", (4 * d + nw + sum(n_ch_rows) + (me.rp if me is not None else 0), d), False))
    return spec + [("gamma", (), False)]


def _full_P(plant, Pvars):
    """P coefficients (s + 1) with zeros for the parameters P does not depend on (rate inf, MATH §9.2)."""
    bounded = np.isfinite(plant.box.rate)
    out = [Pvars[0]]
    it = iter(Pvars[1:])
    for b in bounded:
        out.append(next(it) if b else 0 * Pvars[0])
    return out


def _vertex_set(plant):
    return plant.box.vertices(), plant.box.rate_vertices(), tuple(dict.fromkeys(float(x) for x in plant.lam_range))


def _lmis(plant, layout, vars_of, hold, chans, tau_bar, me=None):
    """(f0, F) of every imposed LMI: W at every vertex, P > 0 at the box vertices, R1, R2, D > 0."""
    basis = layout.basis_chunks()
    out = []

    def add(fun):
        out.append(lmi_coefficients(lambda v: fun(vars_of(v)), layout, basis))

    verts, rates, lams = _vertex_set(plant)
    add(lambda v: -v["R1"])
    add(lambda v: -v["R2"])
    for k in range(len(chans)):
        add(lambda v, k=k: -v["D"][k])
    if me is not None:
        add(lambda v: -v["dm"])
    for rho in verts:
        add(lambda v, rho=rho: -_affine_eval(v["P"], rho))
        for rd in rates:
            for lam in lams:
                add(lambda v, rho=rho, rd=rd, lam=lam: hold_lmi(plant, rho, rd, lam, v["gains"], v["P"], v["R1"],
                                                                v["R2"], v["G"], v["gamma"], hold, chans, v["D"],
                                                                tau_bar, me, v.get("dm")))
    return out, len(verts) * len(rates) * len(lams)


def _solve(layout, lmis, eps, label):
    """Minimise gamma: Clarabel (the LMIs as data), and SDPA where Clarabel stops without an answer
    (NumericalError, a limit). Infeasible from the first solver is final."""
    from lpvctrl.lmi.lmisolve import LMIProblem
    from lpvctrl.lmi.solvers import Infeasible, SolverFailed

    k, _ = layout.offsets[[n for n, _, _ in layout.spec].index("gamma")]
    e = np.zeros(layout.size)
    e[k] = 1.0
    lp = LMIProblem(layout.size)
    for f0, F in lmis:
        lp.add_lmi(f0, F, eps)
    lp.add_linear(e, 0.0)
    try:
        x, rep = lp.solve(e, label=label)
    except Infeasible:
        raise
    except SolverFailed as exc:  # Clarabel stopped (NumericalError, a limit): the other solver, as the analysis does
        from lpvctrl.lmi.solvers import available_solvers

        if "SDPA" not in available_solvers():
            raise
        try:
            x, rep = lp.solve_sdpa(e, label=f"{label} (SDPA after Clarabel's {exc.status})")
        except SolverFailed as again:
            raise SolverFailed(f"{exc}; then {again}", status=again.status) from None
    return layout.unpack(x), rep


def _worst_at(plant, v: dict, rho, rates, lams, hold, chans, tau_bar, me) -> float:
    """Largest eigenvalue of -P(rho) and of the held-loop LMI at rho over the rate vertices and lams."""
    worst = float(np.linalg.eigvalsh(-_affine_eval(v["P"], rho))[-1])
    for rd in rates:
        for lam in lams:
            M = hold_lmi(plant, rho, rd, lam, v["gains"], v["P"], v["R1"], v["R2"], v["G"], v["gamma"], hold,
                         chans, v["D"], tau_bar, me, v.get("dm"))
            worst = max(worst, float(np.linalg.eigvalsh(0.5 * (M + M.T))[-1]))
    return worst


def numeric_worst(plant, v: dict, hold, chans, tau_bar=None, me=None) -> float:
    """Largest eigenvalue of every imposed LMI at the values v (numpy; < 0: the certificate holds)."""
    verts, rates, lams = _vertex_set(plant)
    neg = [-v["R1"], -v["R2"]] + [-Dk for Dk in v["D"]] + ([-np.atleast_2d(v["dm"])] if me is not None else [])
    worst = max(float(np.linalg.eigvalsh(0.5 * (M + M.T))[-1]) for M in neg)
    for rho in verts:
        worst = max(worst, _worst_at(plant, v, rho, rates, lams, hold, chans, tau_bar, me))
    return worst


def fine_worst(plant, v: dict, hold, chans, k: int = 5, tau_bar=None, me=None) -> float:
    """W and -P on a k^s grid of the box (all rate vertices, lam at both ends and mid): a sanity
    check between the vertices (the multi-affine argument says it cannot fail)."""
    import itertools

    axes = [np.linspace(lo, hi, k) for lo, hi in zip(plant.box.lower, plant.box.upper)]
    _, rates, lams = _vertex_set(plant)
    lams = tuple(lams) + (0.5 * (lams[0] + lams[-1]),)
    worst = -np.inf
    for rho in itertools.product(*axes):
        worst = max(worst, _worst_at(plant, v, np.array(rho), rates, lams, hold, chans, tau_bar, me))
    return worst


@dataclass
class HoldAnalysis:
    """gamma certified on the whole box for the held loop; the LKF and multipliers; max_eig (the
    numpy re-check of every imposed LMI, < 0 proves it) and fine_max_eig (between the vertices)."""

    gamma: float
    hold: float
    tau_bar: float
    values: dict = field(repr=False)
    max_eig: float = float("nan")
    fine_max_eig: float = float("nan")
    n_lmis: int = 0
    lmi_size: int = 0
    n_vars: int = 0
    status: str = ""
    seconds: float = 0.0

    @property
    def holds(self) -> bool:
        return bool(self.max_eig < 0 and self.fine_max_eig < 0 and np.isfinite(self.gamma))


def _gains_lists(ctrl):
    return {k: [np.asarray(c) for c in ctrl.gains[k]] for k in GAIN_KEYS}


def lmi_size(plant, chans, me=None) -> tuple[int, int]:
    """(rows of one W, number of W's): measure before solving."""
    d = 2 * plant.n
    verts, rates, lams = _vertex_set(plant)
    extra = me.rp + me.rq if me is not None else 0
    return (4 * d + plant.nw + plant.nz + 2 * sum(len(c.rows) for c in chans) + extra,
            len(verts) * len(rates) * len(lams))


def analysis_shape(plant, mismatch=None, model_error=None) -> tuple[int, int, int]:
    """(vertex LMIs, rows of each, decision variables) of :func:`hold_analysis` on ``plant``."""
    chans = hold_channels(plant, mismatch)
    me = model_error_channel(plant, model_error)
    size, n = lmi_size(plant, chans, me)
    return n, size, VarLayout(_lkf_spec(plant, [len(c.rows) for c in chans], True, True, me)).size


def hold_analysis(plant, ctrl: Controller, hold: float, *, mismatch=None, tau_bar: float | None = None,
                  eps: float = 1e-7, fine: int = 5, retries: int = 2, model_error=None) -> HoldAnalysis:
    """Minimise gamma over (P, R1, R2, G, D) for a fixed controller with its output held for
    ``hold`` seconds: the whole-box certificate of the module docstring (controllers on rho_bar;
    ``mismatch`` dbar (s,) on the plant side, or None; ``model_error`` a :class:`ModelError` (or
    its dict), or None; size 0 is the certificate without it). hold = 0 is the Q = 0 certificate of the
    continuous controller. A solution that fails the numpy re-check is solved again with the
    margin eps x 100 (up to ``retries`` times). Raises Infeasible / SolverFailed."""
    from lpvctrl.lmi.solvers import SolverFailed

    if not (np.isfinite(hold) and hold >= 0):
        raise ValueError(f"hold: expected a control period >= 0 (s), got {hold!r}")
    t0 = time.perf_counter()
    ctrl.check_plant(plant)
    _check_common_plant(plant)
    check_split_affine(plant, ctrl)
    chans = hold_channels(plant, mismatch)
    me = model_error_channel(plant, model_error)
    gains = _gains_lists(ctrl)
    rs = [len(c.rows) for c in chans]
    layout = VarLayout(_lkf_spec(plant, rs, True, True, me))

    def vars_of(v):
        return {"gains": gains, "P": _full_P(plant, v["P"]), "R1": v["R1"], "R2": v["R2"], "G": v["G"],
                "D": list(v.get("D", [])), "gamma": v["gamma"], "dm": v.get("dm")}

    lmis, n = _lmis(plant, layout, vars_of, hold, chans, tau_bar, me)
    size, _ = lmi_size(plant, chans, me)
    t1 = float(plant.delay.tau_bar if tau_bar is None else tau_bar)
    best = None
    # an interior-point solution accurate only to the solver's tolerance can violate an LMI by
    # about that much: solve again with a larger margin (the certificate is the numpy re-check)
    for k in range(retries + 1):
        e = eps * 10 ** (2 * k)
        try:
            v, rep = _solve(layout, lmis, e, label=f"hold certificate (T_c = {hold:g} s)")
        except SolverFailed:
            if k == retries and best is None:
                raise
            continue
        vals = vars_of(v)
        vals["gamma"] = float(np.asarray(vals["gamma"]).reshape(()))
        worst = numeric_worst(plant, vals, hold, chans, tau_bar, me)
        fw = fine_worst(plant, vals, hold, chans, fine, tau_bar, me) if worst < 0 else worst
        res = HoldAnalysis(vals["gamma"], float(hold), t1, vals, worst, fw, n, size, layout.size, rep.status,
                           time.perf_counter() - t0)
        if best is None or (res.holds and (not best.holds or res.gamma < best.gamma)):
            best = res
        if res.holds:
            break
    best.seconds = time.perf_counter() - t0
    return best


def _controller_step(plant, G, D, hold, chans, eps, tau_bar, me=None, dm=None):
    rs = [len(c.rows) for c in chans]
    layout = VarLayout(gain_spec(plant) + _lkf_spec(plant, rs, False, False))

    def vars_of(v):
        return {"gains": gains_from(v, plant), "P": _full_P(plant, v["P"]), "R1": v["R1"], "R2": v["R2"],
                "G": G, "D": D, "gamma": v["gamma"], "dm": dm}

    lmis, _ = _lmis(plant, layout, vars_of, hold, chans, tau_bar, me)
    v, rep = _solve(layout, lmis, eps, label="hold V-K controller step")
    return vars_of(v)["gains"], rep


@dataclass
class HoldVK:
    """The controller synthesised for the hold (V-K from a start controller) and its history:
    gammas[0] is the start controller's hold certificate, each next one an accepted round's."""

    controller: Controller
    analysis: HoldAnalysis
    gammas: list
    history: list = field(default_factory=list)


def hold_vk(plant, ctrl: Controller, hold: float, *, mismatch=None, rtol: float = 0.01, max_iter: int = 6,
            eps: float = 1e-7, tau_bar: float | None = None, progress: bool = False, model_error=None) -> HoldVK:
    """Synthesis for the hold: V-K iteration (MATH §9.4) on W from ``ctrl``. Analysis step: the
    controller fixed, (P, R1, R2, G, D, gamma) free; controller step: G and D fixed, (controller,
    P, R1, R2, gamma) free (Ma, Mb, Ba affine in rho, Ca, Cb, Da constant: the loop stays
    affine). A round counts only if the analysis of the proposed controller holds (numpy) and
    is no worse; stops when a round lowers gamma by less than ``rtol`` or after ``max_iter``."""
    import sys

    from lpvctrl.lmi.solvers import Infeasible, SolverFailed

    def say(msg):
        if progress:
            print(msg, file=sys.stderr, flush=True)

    a = hold_analysis(plant, ctrl, hold, mismatch=mismatch, tau_bar=tau_bar, eps=eps, model_error=model_error)
    if not a.holds:
        raise SolverFailed(f"hold certificate of the start controller does not hold numerically "
                           f"(max eig {a.max_eig:.2e}, fine {a.fine_max_eig:.2e})")
    chans = hold_channels(plant, mismatch)
    me = model_error_channel(plant, model_error)
    gammas = [a.gamma]
    hist = [("analysis", a.gamma, a.seconds, True)]
    say(f"hold V-K: start gamma {a.gamma:.5g} (T_c = {hold:g} s)")
    best_c, best_a = ctrl, a
    for it in range(max_iter):
        t = time.perf_counter()
        try:
            gains, _ = _controller_step(plant, best_a.values["G"], best_a.values["D"], hold, chans, eps, tau_bar, me,
                                        best_a.values.get("dm"))
        except (Infeasible, SolverFailed) as exc:
            hist.append(("controller", float("nan"), time.perf_counter() - t, False))
            say(f"hold V-K round {it + 1}: controller step failed ({exc}); stop")
            break
        cand = dataclasses.replace(best_c, gains={k: np.array(gains[k]) for k in GAIN_KEYS})
        try:
            a2 = hold_analysis(plant, cand, hold, mismatch=mismatch, tau_bar=tau_bar, eps=eps, model_error=model_error)
        except (Infeasible, SolverFailed, ValueError) as exc:
            hist.append(("analysis", float("nan"), time.perf_counter() - t, False))
            say(f"hold V-K round {it + 1}: analysis of the proposal failed ({exc}); stop")
            break
        ok = a2.holds and a2.gamma <= best_a.gamma
        hist.append(("round", a2.gamma, time.perf_counter() - t, ok))
        say(f"hold V-K round {it + 1}: gamma {a2.gamma:.5g} ({'accepted' if ok else 'rejected'})")
        if not ok:
            break
        drop = (best_a.gamma - a2.gamma) / best_a.gamma
        best_c, best_a = cand, a2
        gammas.append(a2.gamma)
        if drop < rtol:
            break
    out = dataclasses.replace(best_c, gamma=best_a.gamma)
    return HoldVK(out, best_a, gammas, hist)
