"""The synthesis pipeline: build -> solve (minimise gamma) -> condition -> recover -> certify."""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from lpvctrl.certify.certificate import Certificate, certify
from lpvctrl.model.controller import Controller, Provenance
from lpvctrl.lmi.recover import recover_controller
from lpvctrl.lmi.synthesis import SynthesisProblem, build_synthesis, points_per_axis
from lpvctrl.model.plant import Plant
from lpvctrl.lmi.solvers import CERTIFY_SOLVER, DEFAULT_SOLVER, Infeasible, SolveReport, SolverFailed, solve
from lpvctrl.options import CertificateKind, SynthesisOptions

__all__ = ["SynthesisResult", "CertificationError", "synthesize"]


class CertificationError(RuntimeError):
    """The synthesised controller failed its independent certificate; ``.result`` holds everything."""

    def __init__(self, message: str, result: "SynthesisResult"):
        super().__init__(message)
        self.result = result


def certificate_solver(certificate: str, certify_solver: str | None) -> str:
    """The analysis solver a certificate uses: ``certify_solver``, or by default CERTIFY_SOLVER
    for the full certificate and SDPA for the fast one."""
    if certify_solver is not None:
        return certify_solver
    return CERTIFY_SOLVER if CertificateKind.parse(certificate) == CertificateKind.FULL else "SDPA"


@dataclass
class SynthesisResult:
    """controller: the recovered controller (gamma = its guarantee: the whole-box certified gamma
    when the certificate passed, else the synthesis's claim); gamma_star: the optimum
    of the first pass; history: (iteration, objective) of the gamma pass; reports: one SolveReport a
    pass; times (s) per stage; certificate: the independent checks (None if not run)."""

    controller: Controller
    gamma_star: float
    history: list[tuple[int, float]]
    reports: dict[str, SolveReport]
    times: dict[str, float]
    certificate: Certificate | None
    values: dict = field(repr=False, default_factory=dict)
    conditioning: dict = field(default_factory=dict)

    def _conditioning_word(self) -> str:
        if not self.conditioning.get("enabled", True):
            return "claimed, not conditioned"
        if "unconditioned gains are kept" in str(self.conditioning.get("status", "")) or \
                "kept the gamma-optimal solution" in str(self.conditioning.get("status", "")):
            return "unconditioned: the conditioning pass found nothing better"
        return "conditioned"

    def summary(self) -> str:
        c = self.controller
        t = ", ".join(f"{k} {v:.2f}" for k, v in self.times.items())
        lines = [
            f"plant {c.plant_name}: guarantee gamma = {c.gamma:.4f} "
            f"({'certified on the ' + self.certificate.coverage.region if self.certificate and self.certificate.passed else 'synthesis claim, not certified'}); "
            f"synthesis gamma* = {self.gamma_star:.4f} (first pass), {c.provenance.gamma_claimed or c.gamma:.4f} "
            f"({self._conditioning_word()})",
            f"  solver {c.info.get('solver')}: {', '.join(f'{k} {r.status} ({len(r.history)} it)' for k, r in self.reports.items())}",
            f"  largest gain entry {self.conditioning.get('max_gain', float('nan')):.3g}, "
            f"cond(I - XY) {self.conditioning.get('cond_I_minus_XY', float('nan')):.3g}",
            f"  times (s): {t}",
        ]
        if self.certificate is not None:
            lines.append(self.certificate.summary())
        return "\n".join(lines)


def _max_eig(sp: SynthesisProblem, values: dict) -> float:
    """Largest eigenvalue of every imposed LMI at ``values`` (negative: all strictly satisfied)."""
    from lpvctrl.lmi.synthesis import lmi_blocks_numeric

    worst = -np.inf
    for rho in sp.points:
        for rd in sp.rate_vertices:
            for lam in sp.lams:
                L = lmi_blocks_numeric(sp.plant, values, rho, rd, lam, sp.delay_rate, sp.mismatch)
                worst = max(worst, float(np.linalg.eigvalsh(0.5 * (L + L.T))[-1]))
    for rho in sp.plant.box.vertices():
        Pt = values["Pt"][0] + sum(r * P for r, P in zip(rho, values["Pt"][1:]))
        worst = max(worst, float(-np.linalg.eigvalsh(Pt)[0]))
    return worst


def _say(progress: bool, msg: str) -> None:
    if progress:
        print(msg, file=sys.stderr, flush=True)


def synthesize(plant: Plant, mode: str = "vertex", grid: int | None = None, *, solver: str = DEFAULT_SOLVER,
               eps: float = 1e-6, condition: bool = True, gamma_slack: float = 1.05, beta: float = 1.5,
               factorization: str = "svd", certify_result: bool = True, certify_solver: str | None = None,
               delay_rate="grad", certify_region: str = "box", mismatch=None, controller_rho: str = "own",
               mismatch_eps=None, certificate: str = "full", hold: float | None = None, hold_iter: int = 6,
               hold_mismatch=None, progress: bool = False) -> SynthesisResult:
    """Synthesise a distributed controller for ``plant`` and certify it independently.

    The options are parsed once, here, into a :class:`lpvctrl.options.SynthesisOptions` (each
    takes its string form or its type; every cross-option rule is refused before any solve).

    mode: "vertex" (exact for the multi-affine LMI) or "grid" (grid points per axis, default the
    paper's 50 points overall). Conditioning pass (MATH §4.7): gamma <= gamma_slack * gamma*,
    [[Y, beta I], [beta I, X]] >= 0, minimise tr X + tr Y; if that pass fails, the gamma-optimal
    solution is kept and the failure is recorded in ``conditioning``.
    delay_rate: "grad" (tau_dot = grad tau . rho_dot), "any" (Q~ = 0: any delay rate, MATH §9.1)
    or a bound d in [0, 1) on |tau_dot|; parameters with rate = inf in the plant get a P~
    independent of them (MATH §9.2). The certificate uses the same options. certify_region:
    "box" (the whole-box analysis certificate becomes the controller's gamma, the guarantee;
    the synthesis's own gamma is kept as info["gamma_claimed"]) or "grid".
    mismatch: dbar (s,) per parameter (MATH §9.3) with controller_rho "own"/"common": the
    synthesis with the mismatch channel (:class:`lpvctrl.lmi.synthesis.SynthesisMismatch`), an
    LMI for fixed S-procedure scalars; one common scalar eps is line-searched (log grid then
    golden section on gamma*) unless ``mismatch_eps`` fixes it. The certificate then covers dbar.
    certificate (with certify_result): "full" (:func:`lpvctrl.certify.certify`: the whole-box
    analysis, the grid cross-check, the LMI re-checks, frozen spectra), "fast"
    (:func:`lpvctrl.certify.fast.fast_certificate`: the synthesis LMI at the vertices and the LKF
    transfer, solver-free, then the reduced analysis LMI on the whole box for the tight gamma; no
    grid cross-check) or "claim" (the fast one without its solve: the synthesis's own gamma,
    proved on the whole box without a solver). "fast" and "claim" need a plant whose synthesis
    LMI is multi-affine, delay_rate "grad", no mismatch and certify_region "box" (ValueError
    before any solve otherwise). certify_solver: the analysis solver (default: CERTIFY_SOLVER for
    "full", SDPA for "fast", whose other solver is its fallback).
    hold: the controllers' zero-order hold of u, T_c seconds (None: the continuous-time
    controller). The controller is then synthesised for the held loop: the synthesis above gives
    the start, and up to ``hold_iter`` V-K rounds on the whole-box held-loop LMI
    (:func:`lpvctrl.lmi.hold.hold_vk`) lower its gamma; the certificate is
    :func:`lpvctrl.certify.hold_certificate` of the final controller (whole box, the hold and the
    exchange's age of any rate, ``mismatch`` on the plant side), which becomes info["certificate"]
    (the start's kept as info["certificate_start"]). Needs delay_rate "any" and, with a mismatch,
    controller_rho "common" (ValueError before any solve otherwise). hold_mismatch: a plant-side
    mismatch dbar (s,) covered by the hold stage only (its V-K rounds and certificate; the start
    is synthesised without it), instead of ``mismatch``.
    Raises Infeasible / SolverFailed from the solver, CertificationError if a check fails.
    """
    o = _check_options(plant, mode=mode, grid=grid, certificate=certificate, certify_result=certify_result,
                       delay_rate=delay_rate, mismatch=mismatch, controller_rho=controller_rho,
                       certify_region=certify_region, hold=hold, hold_iter=hold_iter, hold_mismatch=hold_mismatch)
    # the typed options from here on (every string form was parsed once, above)
    mode, delay_rate, mismatch, controller_rho = o.mode, o.delay_rate, o.mismatch, o.controller_rho
    certificate, certify_region, hold_mismatch = o.certificate, o.certify_region, o.hold_mismatch
    certify_solver = certificate_solver(certificate, certify_solver)
    from lpvctrl.model.diagnose import check_plant

    plant.check_synthesis_assumptions()  # the blocks that must be zero, by name
    check_plant(plant)  # PBH at every vertex and lambda end, tau_bar against the delay-free scale
    why = _Explain(plant, mismatch, delay_rate)

    times: dict[str, float] = {}
    t = time.perf_counter()
    chans, mismatch_eps, search = _mismatch_channels(plant, mismatch, mismatch_eps, controller_rho, why,
                                                     mode=mode, grid=grid, eps=eps, delay_rate=delay_rate,
                                                     solver=solver, progress=progress)
    times["mismatch_search"] = time.perf_counter() - t
    t = time.perf_counter()
    sp: SynthesisProblem = build_synthesis(plant, mode=mode, grid=grid, eps=eps, delay_rate=delay_rate,
                                           mismatch=chans)
    times["build"] = time.perf_counter() - t
    _say(progress, f"synthesis: {plant.name}, {mode} mode, {len(sp.points)} points x {len(sp.rate_vertices)} rate "
                   f"vertices x {len(sp.lams)} lam = {sp.n_lmis} LMIs of size {8 * plant.n + plant.nw + plant.nz}, "
                   f"{sp.layout.size} decision variables, solver {solver}")
    rep, values = _gamma_pass(sp, solver, why, progress)
    reports = {"gamma": rep}
    times["solve_gamma"] = rep.solve_time + rep.compile_time
    gamma_star = values["gamma"]
    cond_info: dict = {"enabled": condition}
    if condition:
        t = time.perf_counter()
        values = _conditioning_pass(sp, values, gamma_star, cond_info, reports, solver=solver, beta=beta,
                                    gamma_slack=gamma_slack, progress=progress)
        times["solve_condition"] = time.perf_counter() - t
    X, Y = values["X"], values["Y"]
    cond_info["cond_I_minus_XY"] = float(np.linalg.cond(np.eye(plant.n) - X @ Y))
    gamma_claim = float(values["gamma"])
    # the typed record of how it was made (Controller.provenance reads it back), in the file's info
    prov = Provenance(source="synthesis", mode=mode, grid=grid, delay_rate=delay_rate, mismatch=mismatch,
                      controller_rho=controller_rho, certificate_kind=certificate if certify_result else None,
                      gamma_star=gamma_star, gamma_claimed=gamma_claim, factorization=factorization,
                      conditioning=cond_info)
    info = dict(prov.to_info(), solver=solver, eps=eps, solver_status={k: r.status for k, r in reports.items()},
                mismatch_eps=mismatch_eps, mismatch_search=search)
    t = time.perf_counter()
    ctrl = recover_controller(plant, values, factorization=factorization, info=info, gamma=gamma_claim)
    times["recover"] = time.perf_counter() - t
    cond_info["max_gain"] = ctrl.max_gain()
    cert = None
    if certify_result:
        t = time.perf_counter()
        cert = _certificate(plant, ctrl, values, sp, certificate=certificate, certify_solver=certify_solver,
                            mode=mode, grid=grid, delay_rate=delay_rate, certify_region=certify_region,
                            mismatch=mismatch, controller_rho=controller_rho, gamma_claim=gamma_claim,
                            progress=progress)
        times["certify"] = time.perf_counter() - t
    times["total"] = sum(times.values())
    info = dict(info, times=times, certificate=cert.to_dict() if cert else None)
    if cert is not None:
        info.update(coverage=cert.coverage.to_dict(), gamma_grid=cert.gamma_grid)
    gamma_out = cert.gamma_certified if (cert is not None and cert.passed) else gamma_claim
    ctrl = dataclasses.replace(ctrl, info=info, gamma=gamma_out)
    result = SynthesisResult(ctrl, gamma_star, rep.history, reports, times, cert, values, cond_info)
    if cert is not None and not cert.passed:
        raise CertificationError("the synthesised controller failed its certificate:\n" + cert.summary(), result)
    if hold is not None:
        result = _for_hold(plant, result, float(hold), hold_iter,
                           mismatch if hold_mismatch is None else hold_mismatch, progress)
    return result


def _check_options(plant: Plant, **options) -> SynthesisOptions:
    """The options of :func:`synthesize`, parsed once into a :class:`lpvctrl.options.SynthesisOptions`
    (whose construction holds the cross-option rules) and checked against the plant, before any
    solve (ValueError naming the option)."""
    o = SynthesisOptions(**options).check_plant(plant)
    if o.hold_mismatch is not None:
        from lpvctrl.lmi.hold import hold_channels

        hold_channels(plant, o.hold_mismatch)  # its shape and values, before any solve
    if o.needs_vertex_exact_plant:
        from lpvctrl.lmi.synthesis import check_vertex_exactness

        check_vertex_exactness(plant)
    return o


@dataclass(frozen=True)
class _Explain:
    """Turns the solver's infeasibility into one line with the plant's likely cause (other failures pass)."""

    plant: Plant
    mismatch: object
    delay_rate: object

    def __call__(self, exc: SolverFailed) -> SolverFailed:
        if not isinstance(exc, Infeasible):
            return exc
        from lpvctrl.model.diagnose import likely_cause

        cause = likely_cause(self.plant, {"mismatch": self.mismatch, "delay_rate": self.delay_rate})
        return Infeasible(f"{exc}; {cause}", status=getattr(exc, "status", None))


def _mismatch_channels(plant: Plant, mismatch, mismatch_eps, controller_rho: str, why: _Explain, *, mode: str,
                       grid, eps: float, delay_rate, solver: str, progress: bool):
    """The synthesis's mismatch channels (MATH §9.3), their S-procedure scalar and the line search's
    (eps, gamma*) pairs: ``((), mismatch_eps, [])`` without a mismatch; ``mismatch_eps`` None with
    a mismatch: the scalar of :func:`mismatch_line_search`."""
    from lpvctrl.lmi.synthesis import SynthesisMismatch

    search: list[tuple[float, float]] = []
    if mismatch is None:
        return (), mismatch_eps, search
    dbar = np.asarray(mismatch, float)  # parsed and checked against the plant by SynthesisOptions
    idx = [int(j) for j in np.flatnonzero(dbar > 0)]

    def make(e):
        return tuple(SynthesisMismatch(j, float(dbar[j]), float(e), controller_rho) for j in idx)

    def gamma_of(e):
        spx = build_synthesis(plant, mode=mode, grid=grid, eps=eps, delay_rate=delay_rate, mismatch=make(e))
        try:
            g = _solve_synthesis(spx, solver, f"mismatch eps {e:.3g}", False)[1]["gamma"]
        except SolverFailed:
            g = np.inf
        search.append((float(e), float(g)))
        _say(progress, f"  mismatch line search: eps {e:.4g} -> gamma* {g:.5g}")
        return g

    if idx and mismatch_eps is None:
        try:
            mismatch_eps = mismatch_line_search(gamma_of)
        except Infeasible as exc:
            raise why(Infeasible(f"mismatch {dbar.tolist()}: {exc}")) from None
    chans = make(mismatch_eps if mismatch_eps is not None else 1.0) if idx else ()
    return chans, mismatch_eps, search


def mismatch_line_search(gamma_of, golden_steps: int = 4) -> float:
    """The S-procedure scalar eps minimising ``gamma_of(eps)`` (inf where infeasible): the log grid
    1e-3..1e3 (one point a decade), then ``golden_steps`` golden-section steps in log10 eps around its
    best point; returns the best eps evaluated. Raises Infeasible if no grid point is feasible."""
    tried: list[tuple[float, float]] = []

    def g(q: float) -> float:
        e = 10 ** q
        value = gamma_of(e)
        tried.append((float(e), float(value)))
        return value

    logs = np.arange(-3.0, 3.01, 1.0)
    gs = [g(q) for q in logs]
    k = int(np.argmin(gs))
    if not np.isfinite(gs[k]):
        raise Infeasible("no eps in 1e-3..1e3 gives a feasible synthesis")
    a, b = logs[max(k - 1, 0)], logs[min(k + 1, len(logs) - 1)]
    phi = (np.sqrt(5) - 1) / 2
    c, d = b - phi * (b - a), a + phi * (b - a)
    gc, gd = g(c), g(d)
    for _ in range(golden_steps):
        if gc <= gd:
            b, d, gd = d, c, gc
            c = b - phi * (b - a)
            gc = g(c)
        else:
            a, c, gc = c, d, gd
            d = a + phi * (b - a)
            gd = g(d)
    return min(tried, key=lambda p: p[1])[0]


#: the solver whose synthesis problems are handed over as data (LMIProblem.solve_sdpa), not through
#: cvxpy: the same problem (tests/test_lmisolve_sdpa.py solves it both ways), without cvxpy's
#: import and canonicalisation (about 1.3 s of a 3 s synthesis)
DIRECT_SOLVERS = ("SDPA",)


def _solve_synthesis(sp: SynthesisProblem, solver: str, label: str, progress: bool, *, objective=None,
                     extra_lmis=(), extra_rows=()) -> tuple[SolveReport, dict]:
    """Minimise gamma (or ``objective``, (a, a0)) over the synthesis LMIs and the extra ones; the
    report and the solution's values. SDPA gets the problem as data; another solver through cvxpy."""
    a, a0 = sp.gamma_row if objective is None else objective
    if solver in DIRECT_SOLVERS:
        x, rep = sp.direct(extra_lmis, extra_rows).solve_sdpa(a, label=label, progress=progress)
        rep.objective += a0
        return rep, sp.values(x)
    if objective is None and not extra_lmis and not extra_rows:
        prob = sp.problem
    else:
        prob = sp.direct(extra_lmis, extra_rows).to_cvxpy(sp.x, a, a0)
    rep = solve(prob, solver, progress=progress, label=label)
    return rep, sp.values()


def _gamma_pass(sp: SynthesisProblem, solver: str, why: _Explain, progress: bool) -> tuple[SolveReport, dict]:
    """The first pass: minimise gamma; its report and the solution's values."""
    try:
        return _solve_synthesis(sp, solver, "minimise gamma", progress)
    except Infeasible as exc:
        raise why(exc) from None


def _conditioning_pass(sp: SynthesisProblem, values: dict, gamma_star: float, cond_info: dict,
                       reports: dict[str, SolveReport], *, solver: str, beta: float, gamma_slack: float,
                       progress: bool) -> dict:
    """The conditioning pass (MATH §4.7): its values if its solve satisfies every LMI, else ``values``
    (the gamma-optimal solution); records what happened in ``cond_info`` and its report in ``reports``."""
    from lpvctrl.lmi.affine import bblock

    eye = beta * np.eye(sp.plant.n)
    g, g0 = sp.gamma_row
    rows = [(-g, g0 - gamma_slack * gamma_star)]  # gamma <= gamma_slack * gamma*
    lmis = [sp.lmi(lambda v: -bblock([[v["Y"], eye + 0 * v["X"]], [eye + 0 * v["X"], v["X"]]]))]
    trace = sp.linear_coefficients(lambda v: np.trace(v["X"], axis1=-2, axis2=-1) + np.trace(v["Y"], axis1=-2, axis2=-1))
    try:
        rep2, cond_values = _solve_synthesis(sp, solver, "condition (min tr X + tr Y)", progress, objective=trace,
                                             extra_lmis=lmis, extra_rows=rows)
        reports["condition"] = rep2
        worst = _max_eig(sp, cond_values)
        if worst < 0:
            cond_info.update(status=rep2.status, beta=beta, gamma_slack=gamma_slack, max_eig=worst)
            return cond_values
        # an inaccurate solve that violates the LMIs: not a solution
        cond_info.update(status=f"{rep2.status} but an LMI is violated (max eig {worst:.2e}); "
                                "kept the gamma-optimal solution", beta=beta)
        _say(progress, f"conditioning pass violates an LMI (max eig {worst:.2e}); keeping the gamma-optimal solution")
    except SolverFailed as exc:  # costs nothing: the gamma-optimal solution stands
        short = getattr(exc, "status", None) or type(exc).__name__
        cond_info.update(status=f"no better-conditioned solution ({short}); the unconditioned gains are kept",
                         beta=beta, solver_message=str(exc))
        _say(progress, f"conditioning pass: no better-conditioned solution found ({short}); the unconditioned "
                       "gains are kept (gamma and certificate unaffected)")
    return values


def _certificate(plant: Plant, ctrl: Controller, values: dict, sp: SynthesisProblem, *, certificate: str,
                 certify_solver: str, mode: str, grid, delay_rate, certify_region: str, mismatch,
                 controller_rho: str, gamma_claim: float, progress: bool) -> Certificate:
    """The independent certificate of the recovered controller: the fast/claim one or the full one."""
    if certificate != CertificateKind.FULL:
        from lpvctrl.certify.fast import fast_certificate

        _say(progress, f"certificate ({certificate}): synthesis LMI at the vertices, LKF transfer"
                       f"{', reduced analysis LMI on the whole box' if certificate == CertificateKind.FAST else ''}, frozen spectra ...")
        return fast_certificate(plant, ctrl, values, tight=certificate == CertificateKind.FAST, solver=certify_solver)
    k = points_per_axis(plant, mode, grid)
    _say(progress, "certificate: analysis LMI on the whole box and on a 4x finer grid, LMI eigenvalues, "
                   "frozen spectra ...")
    return certify(plant, ctrl, synthesis_points_per_axis=k, values=values, synthesis_points=sp.points,
                   solver=certify_solver, delay_rate=delay_rate, region=certify_region, mismatch=mismatch,
                   controller_rho=controller_rho, gamma_claim=gamma_claim)


def _for_hold(plant, result: "SynthesisResult", hold: float, hold_iter: int, mismatch, progress: bool):
    """The V-K rounds on the held loop from the synthesised controller, and its hold certificate."""
    from lpvctrl.certify.certificate import hold_certificate
    from lpvctrl.lmi.hold import hold_vk

    t = time.perf_counter()
    start = result.controller
    _say(progress, f"hold: V-K on the held loop (T_c = {hold:g} s, up to {hold_iter} rounds) ...")
    vk = hold_vk(plant, start, hold, mismatch=mismatch, max_iter=hold_iter, progress=progress)
    ctrl = vk.controller
    cert = hold_certificate(plant, ctrl, hold, mismatch=mismatch, gamma_claim=vk.analysis.gamma,
                            analysis=vk.analysis)
    times = dict(result.times, hold=time.perf_counter() - t)
    times["total"] = times.get("total", 0.0) + times["hold"]
    info = dict(ctrl.info, times=times, certificate=cert.to_dict(), coverage=cert.coverage.to_dict(),
                certificate_start=start.info.get("certificate"), gamma_grid=None, hold=hold,
                hold_vk={"gammas": [float(g) for g in vk.gammas],
                         "history": [list(h) for h in vk.history]},
                gamma_claimed=vk.analysis.gamma)
    ctrl = dataclasses.replace(ctrl, info=info, gamma=cert.gamma_certified if cert.passed else vk.analysis.gamma)
    # the synthesis variables are those of the start controller, not of this one: not passed on
    out = dataclasses.replace(result, controller=ctrl, certificate=cert, times=times, values={})
    if not cert.passed:
        raise CertificationError("the controller for the hold failed its certificate:\n" + cert.summary(), out)
    return out
