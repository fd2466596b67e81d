"""Independent checks of a controller's claimed gamma (never trust the synthesis solve).

1. ``analysis``: the analysis LMI of MATH §3.3 re-solved for the recovered gains on a grid at
   least four times finer than the synthesis grid (all rate vertices, lam at both ends); the
   returned P, Q, R are then re-checked with numpy (eigvalsh of Theta at every point).
2. ``synthesis_lmi``: the eigenvalues of every synthesis LMI block at the returned solution, on
   the synthesis points and on the finer grid (this also shows the multi-affine argument at work);
   ``lkf_transfer``: the synthesis's own Lyapunov-Krasovskii matrices mapped back through Z
   satisfy the analysis LMI for the recovered gains at the claimed gamma on the finer grid
   (solver-free).
3. ``frozen_spectrum``: the rightmost characteristic roots of every frozen modal closed loop
   over rho (grid) x lam (grid of [lam_min, lam_max]) x tau in [0, tau_bar].
4. ``frozen_hinf``: the peak of the frozen delay transfer matrix over frequency (a lower bound
   on the true L2 gain of each frozen loop): it must not exceed gamma.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from lpvctrl.model.controller import Controller
from lpvctrl.certify.dde import hinf_sweep, spectral_abscissa
from lpvctrl.lmi.analysis import analyze_controller, certificate_points, theta_blocks
from lpvctrl.model.modal import closed_loop
from lpvctrl.lmi.solvers import CERTIFY_SOLVER, SolverFailed

__all__ = ["Check", "Certificate", "certify"]


@dataclass
class Check:
    """One check: passed, margin (positive = passed by that much), a human-readable detail."""

    name: str
    passed: bool
    margin: float
    detail: str
    data: dict = field(default_factory=dict)


@dataclass
class Certificate:
    """All checks; ``passed`` only if every one passed. gamma_claimed: what the controller claims;
    gamma_certified: what the independent analysis LMI certifies (None if it failed)."""

    gamma_claimed: float | None
    gamma_certified: float | None
    checks: list[Check]
    seconds: float

    @property
    def passed(self) -> bool:
        return bool(self.checks) and all(c.passed for c in self.checks)

    def to_dict(self) -> dict:
        return {"passed": self.passed, "gamma_claimed": self.gamma_claimed, "gamma_certified": self.gamma_certified,
                "seconds": self.seconds, "checks": [asdict(c) for c in self.checks]}

    def summary(self) -> str:
        lines = [f"certificate: {'PASSED' if self.passed else 'FAILED'}  "
                 f"(gamma claimed {_fmt(self.gamma_claimed)}, certified {_fmt(self.gamma_certified)}, {self.seconds:.1f} s)"]
        for c in self.checks:
            lines.append(f"  [{'ok' if c.passed else 'FAIL'}] {c.name:16s} margin {c.margin: .3e}  {c.detail}")
        return "\n".join(lines)


def _fmt(x):
    return "-" if x is None else f"{x:.4f}"


def _check_analysis(plant, ctrl, pts, gamma_claim, solver) -> tuple[Check, float | None]:
    try:
        res = analyze_controller(plant, ctrl, pts, solver=solver)
    except SolverFailed as exc:
        return Check("analysis", False, -np.inf, f"no certificate on {len(pts)} points: {exc}"), None
    # re-check the returned P, Q, R with numpy (independent of the solver's own tolerance)
    worst = -np.inf
    for rho in pts:
        P = res.P[0] + sum(r * Pj for r, Pj in zip(rho, res.P[1:]))
        worst = max(worst, float(np.max(-np.linalg.eigvalsh(P))))
        for rd in plant.box.rate_vertices():
            dP = sum(v * Pj for v, Pj in zip(rd, res.P[1:])) if len(res.P) > 1 else 0 * P
            for lam in dict.fromkeys(plant.lam_range):
                cl = closed_loop(plant, ctrl.at(rho), rho, lam)
                T = theta_blocks(cl, P, dP, res.Q, res.R, res.gamma, plant.delay.tau_bar,
                                 float(plant.delay.tau_dot(rd)))
                worst = max(worst, float(np.max(np.linalg.eigvalsh(0.5 * (T + T.T)))))
    worst = max(worst, float(np.max(-np.linalg.eigvalsh(res.Q))), float(np.max(-np.linalg.eigvalsh(res.R))))
    g = res.gamma
    ok_lmi = worst < 0
    ok_gamma = gamma_claim is None or g <= gamma_claim * (1 + 1e-6)
    margin = min(-worst, (gamma_claim - g) / gamma_claim if gamma_claim else np.inf)
    detail = (f"gamma {g:.4f} on {len(pts)} points x {len(plant.box.rate_vertices())} rate vertices x lam in "
              f"{list(dict.fromkeys(plant.lam_range))} ({res.n_lmis} LMIs, {res.report.solver} {res.report.status}); "
              f"max eig Theta {worst:.2e}")
    return Check("analysis", ok_lmi and ok_gamma, margin, detail,
                 {"gamma": g, "max_eig": worst, "points": len(pts), "solver_status": res.report.status}), g


def _check_synthesis_lmi(plant, values, pts) -> Check:
    from lpvctrl.lmi.synthesis import lmi_blocks_numeric

    worst = -np.inf
    for rho in pts:
        for rd in plant.box.rate_vertices():
            for lam in dict.fromkeys(plant.lam_range):
                L = lmi_blocks_numeric(plant, values, rho, rd, lam)
                worst = max(worst, float(np.max(np.linalg.eigvalsh(0.5 * (L + L.T)))))
        Pt = values["Pt"][0] + sum(r * P for r, P in zip(rho, values["Pt"][1:]))
        worst = max(worst, float(np.max(-np.linalg.eigvalsh(Pt))))
    return Check("synthesis_lmi", worst < 0, -worst,
                 f"max eig of L and -P~ over {len(pts)} points, all rate vertices, lam at both ends: {worst:.2e}",
                 {"max_eig": worst})


def _check_lkf_transfer(plant, ctrl, values, pts, factorization: str) -> Check:
    """The synthesis's own Lyapunov-Krasovskii matrices, mapped back (P = Z^-T P~ Z^-1, same for
    Q, R), must satisfy the analysis LMI Theta < 0 for the recovered gains at the claimed gamma on
    the fine grid (MATH §4.6 steps 3-4). Solver-free: numpy eigenvalues only."""
    from lpvctrl.lmi.recover import factor_NM

    X, Y = values["X"], values["Y"]
    n = plant.n
    _, MT = factor_NM(X, Y, factorization)
    Z = np.block([[Y, np.eye(n)], [MT, np.zeros((n, n))]])
    Zi = np.linalg.inv(Z)
    back = lambda M: Zi.T @ M @ Zi  # noqa: E731
    Pc = [back(P) for P in values["Pt"]]
    Q, R = back(values["Qt"]), back(values["Rt"])
    g = float(ctrl.gamma)
    worst = -np.inf
    for rho in pts:
        P = Pc[0] + sum(r * Pj for r, Pj in zip(rho, Pc[1:]))
        worst = max(worst, float(-np.linalg.eigvalsh(0.5 * (P + P.T))[0]))
        for rd in plant.box.rate_vertices():
            dP = sum(v * Pj for v, Pj in zip(rd, Pc[1:]))
            for lam in dict.fromkeys(plant.lam_range):
                cl = closed_loop(plant, ctrl.at(rho), rho, lam)
                T = theta_blocks(cl, P, dP, Q, R, g, plant.delay.tau_bar, float(plant.delay.tau_dot(rd)))
                worst = max(worst, float(np.linalg.eigvalsh(0.5 * (T + T.T))[-1]))
    # eigenvalues are relative to the scale of the matrices: report the margin relative to it
    scale = max(np.abs(P).max() for P in Pc + [Q, R])
    return Check("lkf_transfer", worst < 0, -worst / scale,
                 f"synthesis LKF mapped back: max eig of Theta(P, Q, R, gamma claimed {g:.4f}) over {len(pts)} points "
                 f"= {worst:.2e} (relative {worst / scale:.2e})", {"max_eig": worst, "scale": scale})


def _frozen(plant, ctrl, rho_pts, n_lam: int, n_tau: int, gamma: float | None) -> tuple[Check, Check]:
    lams = np.linspace(*plant.lam_range, n_lam)
    taus = np.linspace(0.0, plant.delay.tau_bar, n_tau)
    worst_re, worst_at = -np.inf, None
    peak, peak_at = 0.0, None
    for rho in rho_pts:
        g = ctrl.at(rho)
        for lam in lams:
            cl = closed_loop(plant, g, rho, lam)
            for tau in taus:
                a = spectral_abscissa(cl.A1, cl.A2, tau)
                if a > worst_re:
                    worst_re, worst_at = a, (rho.tolist(), float(lam), float(tau))
            tau = float(plant.delay.tau(rho))
            h, w = hinf_sweep(cl, tau)
            if h > peak:
                peak, peak_at = h, (rho.tolist(), float(lam), tau, w)
    spec = Check("frozen_spectrum", worst_re < 0, -worst_re,
                 f"max Re of characteristic roots over {len(rho_pts)} rho x {n_lam} lam x {n_tau} tau: "
                 f"{worst_re:.4f} at (rho, lam, tau) = {worst_at}", {"max_re": worst_re, "at": worst_at})
    ok = worst_re < 0 and (gamma is None or peak <= gamma * (1 + 1e-9))
    hinf = Check("frozen_hinf", ok, (gamma - peak) if gamma is not None else 0.0,
                 f"peak frozen gain {peak:.4f} (at rho, lam, tau(rho), omega = {peak_at}) <= gamma {_fmt(gamma)}",
                 {"peak": peak, "at": peak_at})
    return spec, hinf


def certify(plant, ctrl: Controller, *, synthesis_points_per_axis: int = 2, values: dict | None = None,
            synthesis_points: np.ndarray | None = None, solver: str = CERTIFY_SOLVER, factor: int = 4,
            n_lam: int = 9, n_tau: int = 5) -> Certificate:
    """Run every independent check on ``ctrl`` for ``plant``; see the module docstring.

    synthesis_points_per_axis: the synthesis grid (2 for vertex mode); the analysis grid is
    ``factor`` times finer. values: the synthesis variables, when known, for the LMI re-check.
    gamma checked against: ctrl.gamma when set, else the analysis result itself (published gains).
    """
    t0 = time.perf_counter()
    ctrl.check_plant(plant)
    pts = certificate_points(plant.box, synthesis_points_per_axis, factor)
    checks = []
    ana, g_cert = _check_analysis(plant, ctrl, pts, ctrl.gamma, solver)
    checks.append(ana)
    if values is not None:
        sp = pts if synthesis_points is None else np.vstack([synthesis_points, pts])
        checks.append(_check_synthesis_lmi(plant, values, sp))
        checks.append(_check_lkf_transfer(plant, ctrl, values, pts, ctrl.info.get("factorization", "svd")))
    gamma_ref = ctrl.gamma if ctrl.gamma is not None else g_cert
    with threadpool_limits(1):  # thousands of small eigenproblems: threads only contend
        checks.extend(_frozen(plant, ctrl, pts, n_lam, n_tau, gamma_ref))
    return Certificate(ctrl.gamma, g_cert, checks, time.perf_counter() - t0)
