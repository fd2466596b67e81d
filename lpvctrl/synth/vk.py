"""V-K iteration (MATH §9.4) on the whole-box lifted LMI of :mod:`lpvctrl.lmi.lifted`.

W(rho, rho_dot, lam) (see that module) is affine in (P, Q, R, G, gamma) for a fixed controller
(the analysis step), and affine in (controller, P, Q, R, gamma) for a fixed multiplier G (the
controller step): only the product G H couples G with the controller. The iteration alternates
the two; each step's feasible set contains the previous step's solution, so gamma never
increases (up to solver accuracy, which is why every step is re-checked with numpy and
rejected if an LMI is violated). It stops when gamma falls by less than ``rtol`` (0.1 %) in
one round. The controller keeps the synthesis's parameterisation: Ma, Mb, Ba affine in rho,
Ca, Cb, Da constant (so the closed loop stays affine and the vertices still cover the box).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from lpvctrl.lmi.analysis import WIRTINGER_KEYS
from lpvctrl.lmi.lifted import (LiftedBuilder, WholeBoxAnalysis, analyze_whole_box, check_multi_affine,  # noqa: F401
                                gain_spec, gains_from, lifted_lmi, lkf_spec, numeric_worst)
from lpvctrl.model.controller import GAIN_KEYS, Controller
from lpvctrl.options import Functional

__all__ = ["VKStep", "VKResult", "TightenResult", "vk_iterate", "tighten", "analyze_whole_box", "lifted_lmi"]

_numeric_worst = numeric_worst


def _gains_lists(ctrl: Controller) -> dict:
    return {k: [np.asarray(c) for c in ctrl.gains[k]] for k in GAIN_KEYS}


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


def _controller_step(plant, G, eps, solver, functional="jensen"):
    b = LiftedBuilder(plant, gain_spec(plant) + lkf_spec(plant, False, functional), {"G": G}, eps, functional)
    orig = b.vars

    def vars_(v):
        out = orig(v)
        out["gains"] = gains_from(v, plant)
        return out

    b.vars = vars_
    v, status, _ = b.solve(solver)
    return gains_from(v, plant), v, status


def _checked_analysis(plant, ctrl, eps, functional="jensen"):
    def run(sv):
        a = analyze_whole_box(plant, ctrl, solver=sv, eps=eps, functional=functional)
        if not a.max_eig < 0:  # an inaccurate solve that violates an LMI: let the fallback try
            from lpvctrl.lmi.solvers import SolverFailed

            raise SolverFailed(f"whole-box analysis ({sv}): max eig {a.max_eig:.2e}")
        return a
    return run


def _fallback(fn, solver: str, fallback: str | None):
    """fn(solver); on a solver failure, once more with ``fallback`` (another algorithm)."""
    from lpvctrl.lmi.solvers import SolverFailed

    try:
        return fn(solver)
    except SolverFailed:
        if not fallback or fallback.lower() == solver.lower():
            raise
        return fn(fallback)


def _controller_from(ctrl: Controller, gains: dict, gamma: float, info: dict) -> Controller:
    return dataclasses.replace(ctrl, gains={k: np.array(gains[k]) for k in GAIN_KEYS}, gamma=gamma, info=info)


def vk_iterate(plant, ctrl: Controller, *, rtol: float = 1e-3, max_iter: int = 30, solver: str = "direct",
               eps: float = 1e-7, progress: bool = False, callback=None, fallback: str | None = "SDPA",
               functional: str = "jensen") -> VKResult:
    """V-K iteration from ``ctrl``: analysis (controller fixed; P, Q, R, G, gamma free), then the
    controller step (G fixed; controller, P, Q, R, gamma free), until one round lowers the whole-box
    gamma by less than ``rtol`` (relative) or ``max_iter`` rounds. A step whose solution violates
    an imposed LMI numerically (max eigenvalue >= 0) is rejected and the iteration stops there.
    A step whose solver fails is retried once with ``fallback``. The controller step proposes
    gains; a round counts only if the analysis of the proposal is numerically valid and no worse. Returns the last accepted controller with
    its whole-box gamma (from an analysis step). functional: "jensen" (:func:`lifted_lmi`) or
    "wirtinger" (:func:`lpvctrl.lmi.lifted.lifted_wirtinger_lmi`, the augmented functional in the
    same lifted form: G couples with the controller alone, so both steps stay convex)."""
    import sys

    from lpvctrl.lmi.solvers import SolverFailed

    def say(msg):
        if progress:
            print(msg, file=sys.stderr, flush=True)

    hist: list[VKStep] = []
    t = time.perf_counter()
    ana = _fallback(_checked_analysis(plant, ctrl, eps, functional), solver, fallback)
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

        def attempt(sv):
            ng, vv, st = _controller_step(plant, best_ana.G, eps, sv, functional)
            gg = float(np.asarray(vv["gamma"]).reshape(()))
            W = {k: vv[k] for k in WIRTINGER_KEYS} if functional == Functional.WIRTINGER else None
            ww = numeric_worst(plant, ng, vv["P"], vv["Q"], vv["R"], best_ana.G, gg, W)
            return ng, vv, st, gg, ww

        try:
            new_gains, v, status, gk, worst = _fallback(attempt, solver, fallback)
        except SolverFailed as exc:
            hist.append(VKStep("controller", float("nan"), float("nan"), time.perf_counter() - t, False, str(exc)))
            say(f"V-K: controller step {it} failed ({exc}); stopping")
            break
        # the step only proposes gains: what counts is the analysis of the proposal below (a step
        # whose solution misses an LMI by a little still proposes; its record says so)
        hist.append(VKStep("controller", gk, worst, time.perf_counter() - t, worst < 0, status))
        gains = new_gains
        cand = _controller_from(ctrl, gains, gk, dict(ctrl.info))
        t = time.perf_counter()
        try:
            ana = _fallback(_checked_analysis(plant, cand, eps, functional), solver, fallback)
        except SolverFailed as exc:
            hist.append(VKStep("analysis", float("nan"), float("nan"), time.perf_counter() - t, False, str(exc)))
            say(f"V-K: analysis {it} failed ({exc}); stopping")
            break
        ok = ana.max_eig < 0 and ana.gamma <= best_ana.gamma * (1 + 1e-9)
        hist.append(VKStep("analysis", ana.gamma, ana.max_eig, time.perf_counter() - t, ok, ana.status))
        if not ok:
            say(f"V-K: analysis {it} rejected (gamma {ana.gamma:.5f}, max eig {ana.max_eig:.2e}); stopping")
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
        "vk": {"gammas": gammas, "rtol": rtol, "solver": solver, "eps": eps, "functional": functional,
               "steps": [dataclasses.asdict(h) for h in hist],
               "start_gamma": None if ctrl.gamma is None else float(ctrl.gamma)},
        "whole_box": {"gamma": best_ana.gamma, "max_eig": best_ana.max_eig, "n_lmis": best_ana.n_lmis,
                      "lmi": f"lifted (Finsler multiplier G, vertices; lpvctrl.synth.vk), {functional} functional"},
    })
    final = dataclasses.replace(best_ctrl, gamma=best_ana.gamma, info=info)
    return VKResult(final, gammas, hist, best_ana)


@dataclass
class TightenResult:
    """vk: the iteration; certificate: the project's certificate (lpvctrl.certify) of the final
    controller with no claimed gamma: its whole-box analysis (vertices + multi-convexity), the
    gridded cross-check, spectra and frozen peak; lifted_gamma: the V-K's own whole-box gamma
    (lifted LMI at the vertices); whole_box_gamma: the smaller of the two whole-box values (both
    hold on the whole box), which becomes the controller's gamma; peak_ok: the frozen H-inf peak
    is at or below it."""

    vk: VKResult
    certificate: object | None
    lifted_gamma: float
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
                 f"  lifted LMI ({self.vk.analysis.functional} functional, Finsler multiplier, "
                 f"{self.vk.analysis.n_lmis} vertex LMIs, max eig "
                 f"{self.vk.analysis.max_eig:.2e}): gamma = {self.lifted_gamma:.4f} on the whole box"]
        if self.certificate is not None:
            c = self.certificate
            lines.append(f"  certificate (whole box, multi-convexity): gamma = {_fmt(c.gamma_certified)}; "
                         f"gridded cross-check {_fmt(getattr(c, 'gamma_grid', None))}")
            lines.append("  " + c.summary().replace("\n", "\n  "))
        lines.append(f"  guarantee: gamma = {self.whole_box_gamma:.4f} on the whole box")
        if self.frozen_peak is not None:
            lines.append(f"  frozen H-inf peak {self.frozen_peak:.4f} <= {self.whole_box_gamma:.4f}: "
                         f"{'yes' if self.peak_ok else 'NO'}")
        return "\n".join(lines)

    @property
    def passed(self) -> bool:
        ok = self.vk.analysis.max_eig < 0 and self.peak_ok is not False
        return ok and (self.certificate is None or self.certificate.passed)


def _fmt(x):
    return "-" if x is None else f"{x:.4f}"


def tighten(plant, ctrl: Controller, *, rtol: float = 1e-3, max_iter: int = 30, solver: str = "direct",
            eps: float = 1e-7, certificate: bool = True, progress: bool = False,
            functional: str = "jensen") -> TightenResult:
    """V-K iteration from ``ctrl``, then the final controller's certificate: the project's
    whole-box certificate (with its gridded cross-check, spectra and frozen peak) run with no
    claimed gamma, beside the iteration's own lifted whole-box gamma. functional: of the lifted
    LMI (both steps) and of the certificate's whole-box analysis ("jensen" or "wirtinger")."""
    from lpvctrl.certify.certificate import certify

    t0 = time.perf_counter()
    vk = vk_iterate(plant, ctrl, rtol=rtol, max_iter=max_iter, solver=solver, eps=eps, progress=progress,
                    functional=functional)
    glift = vk.analysis.gamma
    gwb = glift
    cert, peak, ok = None, None, None
    if certificate:
        from lpvctrl.lmi.synthesis import points_per_axis

        if progress:
            import sys

            print("certificate of the final controller (whole box, grid cross-check, frozen spectra) ...",
                  file=sys.stderr, flush=True)
        prov = ctrl.provenance
        k = points_per_axis(plant, prov.mode, prov.grid)
        cert = certify(plant, dataclasses.replace(vk.controller, gamma=None), synthesis_points_per_axis=k,
                       region="box", gamma_claim=None, functional=functional)
        if cert.gamma_certified is not None:
            gwb = min(glift, float(cert.gamma_certified))
        hinf = next(c for c in cert.checks if c.name == "frozen_hinf")
        peak = float(hinf.data["peak"])
        ok = peak <= gwb
    info = dict(vk.controller.info)
    info["whole_box"] = dict(info["whole_box"], lifted_gamma=glift, frozen_peak=peak, frozen_peak_ok=ok,
                             certificate_gamma=None if cert is None else cert.gamma_certified,
                             gamma_grid=None if cert is None else getattr(cert, "gamma_grid", None))
    if cert is not None:
        info["certificate"] = cert.to_dict()
    info["source"] = "V-K iteration"
    vk.controller = dataclasses.replace(vk.controller, gamma=gwb, info=info)
    return TightenResult(vk, cert, glift, gwb, peak, ok, time.perf_counter() - t0)
