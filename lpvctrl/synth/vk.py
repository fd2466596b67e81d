"""V-K iteration (MATH §9.4) on a whole-box form of the analysis LMI.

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

W is affine in (P, Q, R, G, gamma) for a fixed controller (the analysis step), and affine in
(controller, P, Q, R, gamma) for a fixed G (the controller step): only the product G H couples
G with the controller. The iteration alternates the two; each step's feasible set contains the
previous step's solution, so gamma never increases (up to solver accuracy, which is why every
step is re-checked with numpy and rejected if an LMI is violated). It stops when gamma falls by
less than ``rtol`` (0.1 %) in one round.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from lpvctrl.model.controller import GAIN_KEYS, Controller

__all__ = ["WholeBoxAnalysis", "VKStep", "VKResult", "TightenResult", "lifted_lmi", "analyze_whole_box", "vk_iterate", "tighten",
           "check_multi_affine"]

_AFFINE_GAINS = ("Ma", "Mb", "Ba")  # affine in rho; Ca, Cb, Da stay constant (MATH §4.3)


def _affine(coefs, rho):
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

    md = plant.modal(rho, lam)
    g = {k: _affine(gains[k], rho) for k in GAIN_KEYS}
    A1, A2, B, C1, C2, D = _closed_loop_blocks(md, g, lam)
    d, nw, nz = plant.n * 2, plant.nw, plant.nz
    tb = float(plant.delay.tau_bar)
    tdot = float(plant.delay.tau_dot(rho_dot))
    Pr = _affine(P, rho)
    dP = sum(float(q) * Pj for q, Pj in zip(rho_dot, P[1:])) + 0 * P[0]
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


@dataclass
class VKStep:
    kind: str  # "analysis" or "controller"
    gamma: float
    max_eig: float
    seconds: float
    accepted: bool
    status: str


@dataclass
class VKResult:
    """controller: the final controller (gamma = its whole-box certified gamma); history: one
    VKStep per step; gammas: the certified gamma after each analysis step (index 0: the
    starting controller)."""

    controller: Controller
    gammas: list[float]
    history: list[VKStep] = field(default_factory=list)
    analysis: WholeBoxAnalysis | None = None


def _vertex_set(plant):
    lams = tuple(dict.fromkeys(float(x) for x in plant.lam_range))
    return plant.box.vertices(), plant.box.rate_vertices(), lams


def _numeric_worst(plant, gains, P, Q, R, G, gamma) -> float:
    """Largest eigenvalue of every imposed LMI (W at the vertices, -P at the vertices, -Q, -R)."""
    verts, rates, lams = _vertex_set(plant)
    worst = max(float(np.linalg.eigvalsh(-Q)[-1]), float(np.linalg.eigvalsh(-R)[-1]))
    for rho in verts:
        worst = max(worst, float(np.linalg.eigvalsh(-_affine(P, rho))[-1]))
        for rd in rates:
            for lam in lams:
                W = lifted_lmi(plant, rho, rd, lam, gains, P, Q, R, G, gamma)
                worst = max(worst, float(np.linalg.eigvalsh(0.5 * (W + W.T))[-1]))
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
                blk = [_closed_loop_blocks(plant.modal(r, lam), {k: _affine(gains[k], r) for k in GAIN_KEYS}, lam)
                       for r in (a, m, b)]
                for xa, xm, xb in zip(*blk):
                    scale = max(1.0, float(np.abs(xa).max(initial=0)), float(np.abs(xb).max(initial=0)))
                    worst = max(worst, float(np.abs(xm - 0.5 * (xa + xb)).max(initial=0)) / scale)
    if worst > tol:
        raise ValueError(f"plant {plant.name!r}: the closed loop is not affine along a parameter axis "
                         f"(relative deviation {worst:.2e}): the vertex certificate does not cover the box")
    return worst


class _Builder:
    """One step's problem: the LMI W at every vertex, P > 0 at the vertices, Q, R > 0."""

    def __init__(self, plant, spec, fixed, eps):
        from lpvctrl.lmi.affine import VarLayout

        self.plant, self.fixed, self.eps = plant, fixed, eps
        self.layout = VarLayout(spec)

    def vars(self, v):
        out = dict(self.fixed)
        out.update({k: v[k] for k in v})
        return out

    def lmis(self):
        """[(f0, F)] of every imposed LMI (margin eps added by the solve) and the gamma index."""
        from lpvctrl.lmi.affine import lmi_coefficients

        plant, lay = self.plant, self.layout
        basis = lay.basis_chunks()
        out = []

        def add(fun):
            out.append(lmi_coefficients(lambda v: fun(self.vars(v)), lay, basis))

        verts, rates, lams = _vertex_set(plant)
        add(lambda v: -v["Q"])
        add(lambda v: -v["R"])
        for rho in verts:
            add(lambda v, rho=rho: -_affine(v["P"], rho))
            for rd in rates:
                for lam in lams:
                    add(lambda v, rho=rho, rd=rd, lam=lam: lifted_lmi(plant, rho, rd, lam, v["gains"], v["P"], v["Q"],
                                                                      v["R"], v["G"], v["gamma"]))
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


def _lkf_spec(plant, include_G: bool):
    d, s, nw = 2 * plant.n, plant.s, plant.nw
    spec = [(f"P[{j}]", (d, d), True) for j in range(s + 1)] + [("Q", (d, d), True), ("R", (d, d), True)]
    if include_G:
        spec.append(("G", (3 * d + nw, d), False))
    return spec + [("gamma", (), False)]


def _gain_spec(plant):
    n, nu, ny, s = plant.n, plant.nu, plant.ny, plant.s
    shapes = {"Ma": (n, n), "Mb": (n, n), "Ba": (n, ny), "Ca": (nu, n), "Cb": (nu, n), "Da": (nu, ny)}
    spec = []
    for k in GAIN_KEYS:
        for j in range(s + 1 if k in _AFFINE_GAINS else 1):
            spec.append((f"K{k}[{j}]", shapes[k], False))
    return spec


def _gains_from(v, plant):
    out = {}
    for k in GAIN_KEYS:
        lst = list(v[f"K{k}"])
        if k not in _AFFINE_GAINS:
            lst = lst + [0 * lst[0]] * plant.s
        out[k] = lst
    return out


def analyze_whole_box(plant, ctrl: Controller, *, solver: str = "direct", eps: float = 1e-7) -> WholeBoxAnalysis:
    """Minimise gamma over (P, Q, R, G) for a fixed controller: the lifted LMI at the vertices,
    valid on the whole box (see the module docstring). Raises Infeasible / SolverFailed."""
    t0 = time.perf_counter()
    ctrl.check_plant(plant)
    check_multi_affine(plant, ctrl)
    gains = _gains_lists(ctrl)
    b = _Builder(plant, _lkf_spec(plant, True), {"gains": gains}, eps)
    v, status, n = b.solve(solver)
    g = float(np.asarray(v["gamma"]).reshape(()))
    worst = _numeric_worst(plant, gains, v["P"], v["Q"], v["R"], v["G"], g)
    return WholeBoxAnalysis(g, list(v["P"]), v["Q"], v["R"], v["G"], worst, n, status, time.perf_counter() - t0)


def _controller_step(plant, G, eps, solver):
    b = _Builder(plant, _gain_spec(plant) + _lkf_spec(plant, False), {"G": G}, eps)
    orig = b.vars

    def vars_(v):
        out = orig(v)
        out["gains"] = _gains_from(v, plant)
        return out

    b.vars = vars_
    v, status, _ = b.solve(solver)
    return _gains_from(v, plant), v, status


def _controller_from(ctrl: Controller, gains: dict, gamma: float, info: dict) -> Controller:
    return dataclasses.replace(ctrl, gains={k: np.array(gains[k]) for k in GAIN_KEYS}, gamma=gamma, info=info)


def vk_iterate(plant, ctrl: Controller, *, rtol: float = 1e-3, max_iter: int = 30, solver: str = "direct",
               eps: float = 1e-7, progress: bool = False, callback=None) -> VKResult:
    """V-K iteration from ``ctrl``: analysis (controller fixed; P, Q, R, G, gamma free), then the
    controller step (G fixed; controller, P, Q, R, gamma free), until one round lowers the whole-box
    gamma by less than ``rtol`` (relative) or ``max_iter`` rounds. A step whose solution violates
    an imposed LMI numerically (max eigenvalue >= 0) is rejected and the iteration stops there.
    Returns the last accepted controller with its whole-box gamma (from an analysis step)."""
    import sys

    from lpvctrl.lmi.solvers import SolverFailed

    def say(msg):
        if progress:
            print(msg, file=sys.stderr, flush=True)

    hist: list[VKStep] = []
    t = time.perf_counter()
    ana = analyze_whole_box(plant, ctrl, solver=solver, eps=eps)
    hist.append(VKStep("analysis", ana.gamma, ana.max_eig, time.perf_counter() - t, ana.max_eig < 0, ana.status))
    if ana.max_eig >= 0:
        raise SolverFailed(f"V-K: the whole-box analysis of the starting controller violates an LMI "
                           f"numerically (max eig {ana.max_eig:.2e})")
    gammas = [ana.gamma]
    say(f"V-K: start, whole-box gamma {ana.gamma:.5f}")
    best_ctrl, best_ana = ctrl, ana
    gains = _gains_lists(ctrl)
    for it in range(1, max_iter + 1):
        t = time.perf_counter()
        try:
            new_gains, v, status = _controller_step(plant, best_ana.G, eps, solver)
        except SolverFailed as exc:
            hist.append(VKStep("controller", float("nan"), float("nan"), time.perf_counter() - t, False, str(exc)))
            say(f"V-K: controller step {it} failed ({exc}); stopping")
            break
        gk = float(np.asarray(v["gamma"]).reshape(()))
        worst = _numeric_worst(plant, new_gains, v["P"], v["Q"], v["R"], best_ana.G, gk)
        ok = worst < 0 and gk <= best_ana.gamma * (1 + 1e-6)
        hist.append(VKStep("controller", gk, worst, time.perf_counter() - t, ok, status))
        if not ok:
            say(f"V-K: controller step {it} rejected (gamma {gk:.5f}, max eig {worst:.2e}); stopping")
            break
        gains = new_gains
        cand = _controller_from(ctrl, gains, gk, dict(ctrl.info))
        t = time.perf_counter()
        try:
            ana = analyze_whole_box(plant, cand, solver=solver, eps=eps)
        except SolverFailed as exc:
            hist.append(VKStep("analysis", float("nan"), float("nan"), time.perf_counter() - t, False, str(exc)))
            say(f"V-K: analysis {it} failed ({exc}); stopping")
            break
        ok = ana.max_eig < 0
        hist.append(VKStep("analysis", ana.gamma, ana.max_eig, time.perf_counter() - t, ok, ana.status))
        if not ok:
            say(f"V-K: analysis {it} rejected (max eig {ana.max_eig:.2e}); stopping")
            break
        prev = best_ana.gamma
        best_ctrl, best_ana = cand, ana
        gammas.append(ana.gamma)
        say(f"V-K: round {it}: controller step gamma {gk:.5f}, analysis gamma {ana.gamma:.5f}")
        if callback is not None:
            callback(it, ana.gamma)
        if prev - ana.gamma < rtol * prev:
            break
    info = dict(best_ctrl.info)
    info.update({
        "vk": {"gammas": gammas, "rtol": rtol, "solver": solver, "eps": eps,
               "steps": [dataclasses.asdict(h) for h in hist],
               "start_gamma": None if ctrl.gamma is None else float(ctrl.gamma)},
        "whole_box": {"gamma": best_ana.gamma, "max_eig": best_ana.max_eig, "n_lmis": best_ana.n_lmis,
                      "lmi": "lifted (Finsler multiplier G, vertices; lpvctrl.synth.vk)"},
    })
    final = dataclasses.replace(best_ctrl, gamma=best_ana.gamma, info=info)
    return VKResult(final, gammas, hist, best_ana)


@dataclass
class TightenResult:
    """vk: the iteration; certificate: the project's certificate of the final controller run with
    no claimed gamma (its gridded analysis gives the grid's gamma, its frozen checks the spectra
    and the frozen H-infinity peak); whole_box_gamma: what holds on the whole box; peak_ok: the
    frozen peak is at or below whole_box_gamma."""

    vk: VKResult
    certificate: object | None
    whole_box_gamma: float
    frozen_peak: float | None
    peak_ok: bool | None
    seconds: float

    @property
    def controller(self) -> Controller:
        return self.vk.controller

    def summary(self) -> str:
        g = self.vk.gammas
        lines = [f"V-K iteration: whole-box gamma per round {', '.join(f'{x:.4f}' for x in g)} "
                 f"({len(g) - 1} rounds, {self.seconds:.1f} s)",
                 f"  certified on the whole box (lifted LMI at the {self.vk.analysis.n_lmis} vertex LMIs, "
                 f"max eig {self.vk.analysis.max_eig:.2e}): gamma = {self.whole_box_gamma:.4f}"]
        if self.frozen_peak is not None:
            lines.append(f"  frozen H-inf peak {self.frozen_peak:.4f} <= {self.whole_box_gamma:.4f}: "
                         f"{'yes' if self.peak_ok else 'NO'}")
        if self.certificate is not None:
            lines.append("  cross-check on a grid (the project's certificate, gamma unclaimed):")
            lines.append("  " + self.certificate.summary().replace("\n", "\n  "))
        return "\n".join(lines)

    @property
    def passed(self) -> bool:
        ok = self.vk.analysis.max_eig < 0 and self.peak_ok is not False
        return ok and (self.certificate is None or self.certificate.passed)


def tighten(plant, ctrl: Controller, *, rtol: float = 1e-3, max_iter: int = 30, solver: str = "direct",
            eps: float = 1e-7, grid_check: bool = True, progress: bool = False) -> TightenResult:
    """V-K iteration from ``ctrl``, then the final controller's checks: whole-box gamma (lifted
    LMI), the project's certificate as a gridded cross-check with spectra and frozen peak."""
    from lpvctrl.certify.certificate import certify

    t0 = time.perf_counter()
    vk = vk_iterate(plant, ctrl, rtol=rtol, max_iter=max_iter, solver=solver, eps=eps, progress=progress)
    gwb = vk.analysis.gamma
    cert, peak, ok = None, None, None
    if grid_check:
        from lpvctrl.lmi.synthesis import points_per_axis

        k = points_per_axis(plant, ctrl.info.get("mode", "vertex"), ctrl.info.get("grid"))
        cert = certify(plant, dataclasses.replace(vk.controller, gamma=None), synthesis_points_per_axis=k)
        hinf = next(c for c in cert.checks if c.name == "frozen_hinf")
        peak = float(hinf.data["peak"])
        ok = peak <= gwb
    info = dict(vk.controller.info)
    info["whole_box"] = dict(info["whole_box"], frozen_peak=peak, frozen_peak_ok=ok)
    if cert is not None:
        info["certificate"] = cert.to_dict()
    info["source"] = "V-K iteration"
    vk.controller = dataclasses.replace(vk.controller, info=info)
    return TightenResult(vk, cert, gwb, peak, ok, time.perf_counter() - t0)
