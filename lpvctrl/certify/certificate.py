"""Independent checks of a controller's gamma (never trust the synthesis solve), and what it covers.

1. ``analysis_box`` (the headline): the analysis LMI of MATH §3.3 for the recovered gains on the
   WHOLE box: Theta < 0 at the box vertices x rate vertices x lam ends plus multi-convexity
   along each axis (:mod:`lpvctrl.lmi.analysis`); the solution is re-checked with numpy: every
   LMI, a solver-free bound on max eig Theta over the box, and Theta on a fine grid.
   ``analysis``: the same LMI on a grid at least four times finer than the synthesis grid, a
   cross-check (it claims nothing between its points).
2. ``synthesis_lmi``: the eigenvalues of every synthesis LMI block at the returned solution, on
   the synthesis points and on the finer grid (this also shows the multi-affine argument at work);
   ``lkf_transfer``: the synthesis's own Lyapunov-Krasovskii matrices mapped back through Z
   satisfy the analysis LMI for the recovered gains at the synthesis's gamma on the finer grid
   (solver-free).
3. ``frozen_spectrum``: the rightmost characteristic roots of every frozen modal closed loop
   over rho (grid) x lam (grid of [lam_min, lam_max]) x tau in [0, tau_bar].
4. ``frozen_hinf``: the peak of the frozen delay transfer matrix over frequency (a lower bound
   on the true L2 gain of each frozen loop): it must not exceed gamma.

Every certificate records its :class:`Coverage`: what the gamma is true of.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from lpvctrl.model.controller import Controller
from lpvctrl.certify.dde import hinf_sweep_many, spectral_abscissa_many
from lpvctrl.lmi.analysis import analyze_controller, certificate_points, delay_rate_spec, theta_blocks
from lpvctrl.model.modal import closed_loop
from lpvctrl.lmi.solvers import CERTIFY_SOLVER, SolverFailed, available_solvers
from lpvctrl.options import ANY, AnalysisOptions, ControllerRho, DelayRate, Form, Functional, Region

__all__ = ["Check", "Certificate", "Coverage", "certify", "coverage_for", "hold_certificate"]


def _num(x):
    """JSON-safe float: inf as the string "inf"."""
    return "inf" if isinstance(x, float) and math.isinf(x) else x


def _unnum(x):
    return float("inf") if x == "inf" else float(x)


@dataclass(frozen=True)
class Coverage:
    """What a certified gamma is true of.

    params, lower, upper: the box; rate: |rho_dot_j| <= rate_j (inf: no bound, MATH §9.2);
    tau_bar: 0 <= tau(t) <= tau_bar; delay_rate: "grad" (tau_dot = grad tau . rho_dot, sup
    tau_dot_max), "any" (any rate, sample-and-hold and lost packets included, MATH §9.1) or a
    bound; mismatch: dbar_j per parameter, |rho_ij - rho_bar_j| <= dbar_j for every agent i, no
    rate bound on the mismatch (MATH §9.3); controller_rho: "own" (controllers run on rho_i) or
    "common" (on rho_bar); lam_range: the pattern eigenvalue range; family: any N and any
    switching in a family with eigenvalues there; region: "whole box" or "grid k^s".
    """

    params: tuple
    lower: tuple
    upper: tuple
    rate: tuple
    tau_bar: float
    delay_rate: str
    tau_dot_max: float | None
    mismatch: tuple
    controller_rho: str
    lam_range: tuple
    region: str
    family: str = "any N, any switching in the family"
    #: the controllers' zero-order hold of u covered (s; 0: the continuous-time controller), a
    #: second delay in [0, hold) of any rate, common to every agent (one clock; lpvctrl.lmi.hold)
    hold: float = 0.0
    #: a norm-bounded model error per agent the certificate covers (lpvctrl.lmi.hold.ModelError as
    #: a dict: size, on, rows, how), or None: the plants are taken to be their LPV model exactly
    model_error: dict | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        d["rate"] = [_num(float(r)) for r in self.rate]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Coverage":
        d = dict(d)
        # a file's record: its delay rate and controller rho must be ones a certificate can state
        d["delay_rate"] = str(DelayRate.parse(d["delay_rate"], "coverage.delay_rate"))
        d["controller_rho"] = str(ControllerRho.parse(d["controller_rho"], "coverage.controller_rho"))
        d["rate"] = tuple(_unnum(r) for r in d["rate"])
        for k in ("params", "lower", "upper", "mismatch", "lam_range"):
            d[k] = tuple(d[k])
        return cls(**d)

    def lines(self) -> list[str]:
        box = ", ".join(f"{n} in [{lo:g}, {hi:g}]" for n, lo, hi in zip(self.params, self.lower, self.upper))
        rate = ", ".join(f"|d{n}/dt| <= {'inf (no bound)' if math.isinf(r) else f'{r:g}'}"
                         for n, r in zip(self.params, self.rate))
        rate_kind = DelayRate.parse(self.delay_rate, "coverage.delay_rate")
        if rate_kind.is_any:
            dr = "any rate (sample-and-hold, lost packets; one delay common to all links)"
        elif rate_kind.is_grad:
            dr = f"tau_dot = grad tau . rho_dot (|tau_dot| <= {self.tau_dot_max:g})"
        else:
            dr = f"|tau_dot| <= {rate_kind}"
        own = ControllerRho.parse(self.controller_rho, "coverage.controller_rho") == ControllerRho.OWN
        mm = ("none (one common rho)" if not any(self.mismatch) else
              ", ".join(f"|{n}_i - {n}_bar| <= {m:g}" for n, m in zip(self.params, self.mismatch) if m)
              + f", any rate; controllers on {'their own rho_i' if own else 'rho_bar'}")
        hold = (f"u held over T_c = {self.hold:g} s (zero-order hold, all agents on one clock)" if self.hold
                else "none (continuous-time controller)")
        me = self.model_error
        if me:
            where = ("added to u_i (through B2), |p_i| <= {s:g} |u_i|" if me.get("on") == "input" else
                     "on the state rows " + ("all" if me.get("rows") is None else str(list(me["rows"])))
                     + ", |p_i| <= {s:g} |(x_i, u_i)|").format(s=float(me["size"]))
            model = f"{where} per agent, any time variation; size {me.get('how') or 'given'}"
        else:
            model = "none (the plants are their LPV model)"
        return [f"box: {box}", f"rates: {rate}", f"delay: 0 <= tau <= {self.tau_bar:g}, {dr}",
                f"hold: {hold}", f"mismatch: {mm}", f"model error: {model}",
                f"eigenvalues: [{self.lam_range[0]:g}, {self.lam_range[1]:g}]; {self.family}",
                f"region: {self.region}"]


def coverage_for(plant, *, delay_rate="grad", mismatch=None, controller_rho="own", region="whole box",
                 options: AnalysisOptions | None = None) -> Coverage:
    """The Coverage of a certificate of ``plant`` with these options (or the typed ``options``,
    whose delay rate, mismatch and controller rho then replace the keywords); region: its words
    ("whole box", "grid 9x9")."""
    if options is None:
        options = AnalysisOptions(delay_rate=delay_rate, mismatch=mismatch, controller_rho=controller_rho)
    dr = options.delay_rate
    mm = tuple(float(m) for m in (np.zeros(plant.s) if options.mismatch is None else np.asarray(options.mismatch, float)))
    return Coverage(tuple(plant.params), tuple(map(float, plant.box.lower)), tuple(map(float, plant.box.upper)),
                    tuple(map(float, plant.box.rate)), float(plant.delay.tau_bar), str(dr),
                    dr.tau_dot_max(plant.delay, plant.box), mm, str(options.controller_rho),
                    tuple(map(float, plant.lam_range)), region)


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
    gamma_certified: the headline, what the whole-box analysis LMI certifies (the grid value when
    region="grid"; None if it failed); gamma_grid: the gridded cross-check; coverage: what
    gamma_certified is true of."""

    gamma_claimed: float | None
    gamma_certified: float | None
    checks: list[Check]
    seconds: float
    gamma_grid: float | None = None
    coverage: Coverage | None = None

    @property
    def passed(self) -> bool:
        return bool(self.checks) and all(c.passed for c in self.checks)

    def to_dict(self) -> dict:
        return {"passed": self.passed, "gamma_claimed": self.gamma_claimed, "gamma_certified": self.gamma_certified,
                "gamma_grid": self.gamma_grid, "seconds": self.seconds,
                "coverage": self.coverage.to_dict() if self.coverage else None,
                "checks": [_jsonable_check(c) for c in self.checks]}

    def summary(self) -> str:
        lines = [f"certificate: {'PASSED' if self.passed else 'FAILED'}  "
                 f"(gamma claimed {_fmt(self.gamma_claimed)}, certified {_fmt(self.gamma_certified)}"
                 f"{'' if self.gamma_grid is None else f', grid cross-check {_fmt(self.gamma_grid)}'}, "
                 f"{self.seconds:.1f} s)"]
        if self.coverage is not None:
            lines.append("  covers: " + "\n          ".join(self.coverage.lines()))
        for c in self.checks:
            lines.append(f"  [{'ok' if c.passed else 'FAIL'}] {c.name:16s} margin {c.margin: .3e}  {c.detail}")
        return "\n".join(lines)


def _jsonable_check(c: Check) -> dict:
    d = asdict(c)
    d["margin"] = _num(float(d["margin"])) if isinstance(d["margin"], float) else d["margin"]
    return d


def _fmt(x):
    return "-" if x is None else f"{x:.4f}"


#: how far the grid cross-check may lie above the whole-box value (the solvers' optima differ by a
#: few per cent: Clarabel's "optimal" 0.1348 on the unicycle grid where SDPA finds 0.1279)
CROSS_CHECK_RTOL = 0.10


def cross_check(g_box: float, g_grid: float, rtol: float = CROSS_CHECK_RTOL) -> Check:
    """The grid covers less than the box, so its optimal gamma is at most the box value: a grid
    value above it by more than ``rtol`` is a failed check, never [ok] ("grid cross-check 29.28"
    beside a certified 10.50 was printed [ok] on the published VTOL gains)."""
    ok = bool(g_grid <= g_box * (1 + rtol))
    return Check("cross_check", ok, (g_box * (1 + rtol) - g_grid) / g_box,
                 f"grid gamma {g_grid:.4f} {'<=' if ok else '>'} {1 + rtol:g} x whole-box gamma {g_box:.4f} "
                 f"(the grid covers less: at most the box's, up to the solvers' {rtol:.0%}): "
                 + ("consistent" if ok else "inconsistent, one of the two solver answers is wrong"),
                 {"gamma_box": g_box, "gamma_grid": g_grid, "rtol": rtol})


def _check_analysis(plant, ctrl, pts, gamma_claim, solver, *, region="grid", name="analysis", **opts):
    """The analysis LMI (grid or whole box) with ``opts`` (delay_rate, mismatch, ...), re-checked by numpy."""
    where = f"{len(pts)} points" if region == Region.GRID else "the whole box"
    try:
        res = analyze_controller(plant, ctrl, pts, region=region, solver=solver, **opts)
    except (SolverFailed, ValueError) as exc:
        return Check(name, False, -np.inf, f"no certificate on {where}: {exc}"), None
    g = res.gamma
    worst = res.max_eig
    ok_lmi = res.holds
    extra = ""
    data = {"gamma": g, "max_eig": worst, "points": len(res.points), "solver_status": res.report.status,
            "lmis": res.n_lmis, "seconds": res.seconds, "functional": res.functional}
    if region == Region.BOX:
        extra = (f"; box bound {res.box_bound:.2e}, min curvature eig "
                 f"{min(res.curvature_min_eig.values(), default=0.0):.1e}, "
                 f"fine grid ({res.fine_points} LMIs) max eig {res.fine_max_eig:.2e}")
        data.update(box_bound=res.box_bound, fine_max_eig=res.fine_max_eig, curvature_min_eig=res.curvature_min_eig)
    ok_gamma = gamma_claim is None or g <= gamma_claim * (1 + 1e-6)
    margin = min(-worst, (gamma_claim - g) / gamma_claim if gamma_claim else np.inf)
    nr = len(plant.box.rate_vertices())
    fun = "" if res.functional == Functional.JENSEN else f", {res.functional} functional"
    detail = (f"gamma {g:.4f} on {where}{fun} ({len(res.points)} points x {nr} rate vertices x lam in "
              f"{list(dict.fromkeys(plant.lam_range))}, {res.n_lmis} LMIs, {res.report.solver} {res.report.status}, "
              f"{res.seconds:.1f} s); max eig {worst:.2e}{extra}")
    return Check(name, bool(ok_lmi and ok_gamma), margin, detail, data), g


def _check_synthesis_lmi(plant, values, pts, delay_rate="grad") -> Check:
    from lpvctrl.lmi.synthesis import lmi_blocks_numeric

    worst = -np.inf
    for rho in pts:
        for rd in plant.box.rate_vertices():
            for lam in dict.fromkeys(plant.lam_range):
                L = lmi_blocks_numeric(plant, values, rho, rd, lam, delay_rate)
                worst = max(worst, float(np.max(np.linalg.eigvalsh(0.5 * (L + L.T)))))
        Pt = values["Pt"][0] + sum(r * P for r, P in zip(rho, values["Pt"][1:]))
        worst = max(worst, float(np.max(-np.linalg.eigvalsh(Pt))))
    return Check("synthesis_lmi", worst < 0, -worst,
                 f"max eig of L and -P~ over {len(pts)} points, all rate vertices, lam at both ends: {worst:.2e}",
                 {"max_eig": worst})


def _check_lkf_transfer(plant, ctrl, values, pts, factorization: str, gamma: float, delay_rate="grad") -> Check:
    """The synthesis's own Lyapunov-Krasovskii matrices, mapped back (P = Z^-T P~ Z^-1, same for
    Q, R), must satisfy the analysis LMI Theta < 0 for the recovered gains at the synthesis's
    gamma on the fine grid (MATH §4.6 steps 3-4). Solver-free: numpy eigenvalues only."""
    from lpvctrl.lmi.recover import factor_NM

    X, Y = values["X"], values["Y"]
    n = plant.n
    _, MT = factor_NM(X, Y, factorization)
    Z = np.block([[Y, np.eye(n)], [MT, np.zeros((n, n))]])
    Zi = np.linalg.inv(Z)
    back = lambda M: Zi.T @ M @ Zi  # noqa: E731
    Pc = [back(P) for P in values["Pt"]]
    Q, R = back(values["Qt"]), back(values["Rt"])
    _, tdot = delay_rate_spec(plant.delay, plant.box, delay_rate)
    g = float(gamma)
    worst = -np.inf
    for rho in pts:
        P = Pc[0] + sum(r * Pj for r, Pj in zip(rho, Pc[1:]))
        worst = max(worst, float(-np.linalg.eigvalsh(0.5 * (P + P.T))[0]))
        for rd in plant.box.rate_vertices():
            dP = sum(v * Pj for v, Pj in zip(rd, Pc[1:]))
            for lam in dict.fromkeys(plant.lam_range):
                cl = closed_loop(plant, ctrl.at(rho), rho, lam)
                T = theta_blocks(cl, P, dP, Q, R, g, plant.delay.tau_bar, float(tdot(rd)))
                worst = max(worst, float(np.linalg.eigvalsh(0.5 * (T + T.T))[-1]))
    # eigenvalues are relative to the scale of the matrices: report the margin relative to it
    scale = max(np.abs(P).max() for P in Pc + [Q, R])
    return Check("lkf_transfer", worst < 0, -worst / scale,
                 f"synthesis LKF mapped back: max eig of Theta(P, Q, R, synthesis gamma {g:.4f}) over {len(pts)} points "
                 f"= {worst:.2e} (relative {worst / scale:.2e})", {"max_eig": worst, "scale": scale})


def frozen_checks(plant, ctrl: Controller, rho_pts, n_lam: int = 9, n_tau: int = 5,
                  gamma: float | None = None) -> tuple[Check, Check]:
    """The frozen_spectrum and frozen_hinf checks: the rightmost characteristic root over rho x lam x
    tau in [0, tau_bar] (spectra of every frozen loop in one batched call) and the frozen H-inf peak
    at tau(rho), which must not exceed gamma."""
    lams = np.linspace(*plant.lam_range, n_lam)
    taus = np.linspace(0.0, plant.delay.tau_bar, n_tau)
    A1s, A2s, tt, where = [], [], [], []
    loops, loop_tau, loop_at = [], [], []
    for rho in rho_pts:
        g = ctrl.at(rho)
        tau = float(plant.delay.tau(rho))
        for lam in lams:
            cl = closed_loop(plant, g, rho, lam)
            for t in taus:
                A1s.append(cl.A1), A2s.append(cl.A2), tt.append(t), where.append((rho.tolist(), float(lam), float(t)))
            loops.append(cl), loop_tau.append(tau), loop_at.append((rho.tolist(), float(lam), tau))
    hs, ws = hinf_sweep_many(loops, loop_tau)  # every loop's sweep, the refinements batched together
    peak, peak_at = 0.0, None
    for h, w, at in zip(hs, ws, loop_at):
        if h > peak:
            peak, peak_at = float(h), (*at, float(w))
    ab = spectral_abscissa_many(np.array(A1s), np.array(A2s), np.array(tt))
    k = int(np.argmax(ab))
    worst_re, worst_at = float(ab[k]), where[k]
    spec = Check("frozen_spectrum", worst_re < 0, -worst_re,
                 f"max Re of characteristic roots over {len(rho_pts)} rho x {n_lam} lam x {n_tau} tau: "
                 f"{worst_re:.4f} at (rho, lam, tau) = {worst_at}", {"max_re": worst_re, "at": worst_at})
    return spec, frozen_hinf_check(spec, {"peak": peak, "at": peak_at}, gamma)


def frozen_hinf_check(spec: Check, data: dict, gamma: float | None) -> Check:
    """The frozen_hinf check from the peak found by :func:`frozen_checks` (``data``: peak, at)
    against ``gamma``: it passes only where every frozen loop is stable and the peak is at most gamma."""
    peak, peak_at = data["peak"], data["at"]
    ok = spec.passed and (gamma is None or peak <= gamma * (1 + 1e-9))
    return Check("frozen_hinf", ok, (gamma - peak) if gamma is not None else 0.0,
                 f"peak frozen gain {peak:.4f} (at rho, lam, tau(rho), omega = {peak_at}) <= gamma {_fmt(gamma)}",
                 dict(data))


def certify(plant, ctrl: Controller, *, synthesis_points_per_axis: int = 2, values: dict | None = None,
            synthesis_points: np.ndarray | None = None, solver: str = CERTIFY_SOLVER, factor: int = 4,
            n_lam: int = 9, n_tau: int = 5, region: str = "box", delay_rate="grad", mismatch=None,
            controller_rho: str = "own", multiplier: str = "full", grid_check: bool = True,
            gamma_claim: float | None | str = "auto", functional: str = "jensen") -> Certificate:
    """Run every independent check on ``ctrl`` for ``plant``; see the module docstring.

    region: "box" (headline: the whole-box certificate; the grid analysis stays as a
    cross-check unless grid_check=False) or "grid" (the grid value is the headline, with the
    gridding caveat in its coverage). delay_rate, mismatch (dbar per parameter),
    controller_rho, multiplier: the analysis options of :func:`lpvctrl.lmi.analysis.analyze`.
    synthesis_points_per_axis: the synthesis grid (2 for vertex mode); the cross-check grid is
    ``factor`` times finer. values: the synthesis variables, when known, for the LMI re-checks
    (made with the delay_rate the synthesis used, ``ctrl.provenance.delay_rate``).
    gamma_claim: "auto" = ctrl.gamma when the options are those the controller records (no
    mismatch, the same delay_rate), else none; the analysis must certify at most the claim.
    functional: the headline analysis's Lyapunov-Krasovskii functional, "jensen" (default) or
    "wirtinger" (:func:`lpvctrl.lmi.analysis.theta_wirtinger`: tighter, slower; the grid
    cross-check stays with the Jensen one).
    """
    t0 = time.perf_counter()
    ctrl.check_plant(plant)
    a = AnalysisOptions(delay_rate=delay_rate, mismatch=mismatch, controller_rho=controller_rho, region=region,
                        multiplier=multiplier, functional=functional).check_plant(plant)  # parsed once, here
    syn_dr = ctrl.provenance.delay_rate
    if gamma_claim == "auto":
        gamma_claim = ctrl.gamma if (not a.has_mismatch and a.delay_rate == syn_dr) else None
    pts = certificate_points(plant.box, synthesis_points_per_axis, factor)
    opts = dict(delay_rate=a.delay_rate, mismatch=a.mismatch, controller_rho=a.controller_rho,
                multiplier=a.multiplier)
    functional, region = a.functional, a.region
    checks = []
    g_box = g_grid = None
    # the frozen loops first (numpy, under a second): where one is unstable no Lyapunov-Krasovskii
    # functional exists (each analysis LMI covers every constant delay in [0, tau_bar] at a constant
    # rho), the certificate fails whatever the solvers say, and their minutes are not spent
    with threadpool_limits(1):  # thousands of small eigenproblems: threads only contend
        spec, hinf = frozen_checks(plant, ctrl, pts, n_lam, n_tau, None)

    def analysis(name, **kw):
        if not spec.passed:
            return Check(name, False, -np.inf, f"not solved: a frozen loop is unstable ({spec.detail}), so no "
                                               "Lyapunov-Krasovskii functional exists"), None
        return _check_analysis(plant, ctrl, pts, gamma_claim, solver, name=name, **kw, **opts)

    if region == Region.BOX:
        ana, g_box = analysis("analysis_box", region="box", functional=functional)
        checks.append(ana)
    if region == Region.GRID or grid_check:
        # the grid covers less than the box, so its optimum is at most the box value; the solvers'
        # optima are accurate to a few per cent here (Clarabel's "optimal" 0.1348 on the unicycle
        # grid, where SDPA finds a numpy-verified 0.1279), so only the claim is enforced
        ana, g_grid = analysis("analysis", region="grid", functional=functional if region == Region.GRID else Functional.JENSEN)
        if g_box is not None and g_grid is not None and functional == Functional.JENSEN \
                and not cross_check(g_box, g_grid).passed:
            # a grid value above the box value is a wrong solver answer (one of the two): the grid
            # analysis once more before the cross-check is judged, first in Theta_het's own scale (the
            # reduced form's gamma scaling can end in a loose 'optimal_inaccurate' point on large
            # gains: 29.28 for the published VTOL gains on the grid, where Theta_het gives 10.499),
            # then with another algorithm
            other = next((sv for sv in ("SDPA", "CLARABEL", "SCS") if sv != solver and sv in available_solvers()), None)
            for sv, form in ((solver, Form.SCHUR), (other, Form.REDUCED)):
                if sv is None:
                    continue
                ana2, g2 = _check_analysis(plant, ctrl, pts, gamma_claim, sv, region="grid", name="analysis",
                                           functional=Functional.JENSEN, form=form, **opts)
                if g2 is not None and cross_check(g_box, g2).passed:
                    how = "in Theta_het's form" if form == Form.SCHUR else f"with {sv}"
                    ana2.detail += f" (retried {how}: {solver} gave {g_grid:.4f}, above the box value)"
                    ana, g_grid = ana2, g2
                    break
        checks.append(ana)
        if g_box is not None and g_grid is not None and functional == Functional.JENSEN:
            checks.append(cross_check(g_box, g_grid))
    if values is not None:
        sp = pts if synthesis_points is None else np.vstack([synthesis_points, pts])
        checks.append(_check_synthesis_lmi(plant, values, sp, syn_dr))
        prov = ctrl.provenance
        g_syn = float(prov.gamma_claimed if prov.gamma_claimed is not None else ctrl.gamma)
        checks.append(_check_lkf_transfer(plant, ctrl, values, pts, prov.factorization, g_syn, syn_dr))
    g_head = g_box if region == Region.BOX else g_grid
    gamma_ref = gamma_claim if gamma_claim is not None else g_head
    checks.extend([spec, frozen_hinf_check(spec, hinf.data, gamma_ref)])
    k = pts.shape[0]
    reg = "whole box" if region == Region.BOX else "grid " + "x".join(str(len(np.unique(pts[:, j]))) for j in range(plant.s))
    cov = coverage_for(plant, options=a, region=reg)
    del k
    return Certificate(gamma_claim, g_head, checks, time.perf_counter() - t0, gamma_grid=g_grid, coverage=cov)


def hold_certificate(plant, ctrl: Controller, hold: float, *, mismatch=None, gamma_claim: float | None = None,
                     eps: float = 1e-7, n_lam: int = 9, n_tau: int = 5, analysis=None,
                     model_error=None) -> Certificate:
    """The whole-box certificate of ``ctrl`` with each controller's output held for ``hold``
    seconds (:mod:`lpvctrl.lmi.hold`: the hold as a second delay of any rate in [0, hold), the
    exchange's age in [0, tau_bar] of any rate, plant-side ``mismatch`` dbar (s,) with the
    controllers on the common rho_bar). Checks: ``hold_box`` (the lifted LMI at the vertices,
    re-checked by numpy at the vertices and on a grid between them: < 0 proves it on the box) and
    the frozen spectra / H-inf peaks of the unheld loops (hold 0 is a case the certificate
    covers, so their peak must not exceed its gamma). gamma_claim: what the controller claims
    (None: the certificate's own gamma is the claim). analysis: a :class:`HoldAnalysis` already
    computed for exactly these options (not re-solved; still re-checked by numpy).
    model_error: a :class:`lpvctrl.lmi.hold.ModelError` (or its dict: size, on, rows, how): each
    agent's plant may depart from its LPV model by |p_i| <= size |q_i| (S-procedure channel); the
    coverage records it with its provenance ``how`` (a measured size is not a proof).
    """
    from lpvctrl.lmi.hold import (ModelError, fine_worst, hold_analysis, hold_channels, model_error_channel,
                                  numeric_worst)
    from lpvctrl.lmi.solvers import Infeasible

    t0 = time.perf_counter()
    ctrl.check_plant(plant)
    checks = []
    g = None
    try:
        a = analysis if analysis is not None else hold_analysis(plant, ctrl, hold, mismatch=mismatch, eps=eps,
                                                                model_error=model_error)
        chans = hold_channels(plant, mismatch)
        me = model_error_channel(plant, model_error)
        worst = numeric_worst(plant, a.values, hold, chans, me=me)
        fine = fine_worst(plant, a.values, hold, chans, me=me)
        ok = worst < 0 and fine < 0 and (gamma_claim is None or a.gamma <= gamma_claim * (1 + 1e-6))
        g = a.gamma if ok else None
        checks.append(Check("hold_box", ok, -max(worst, fine),
                            f"held loop (T_c = {hold:g} s) on the whole box: gamma {a.gamma:.4f}"
                            f"{'' if gamma_claim is None else f' <= claim {gamma_claim:.4f}'}, {a.n_lmis} vertex LMIs "
                            f"of size {a.lmi_size}, {a.n_vars} variables, max eig {worst:.2e} at the vertices, "
                            f"{fine:.2e} on a grid between them ({a.status}, {a.seconds:.1f} s)"
                            + (f"; model error {me.eps:g} on the {me.on} (scalar multiplier "
                               f"{float(np.asarray(a.values['dm']).reshape(-1)[0]):.3g})" if me is not None else ""),
                            {"gamma": a.gamma, "max_eig": worst, "fine_max_eig": fine, "hold_s": float(hold),
                             "n_lmis": a.n_lmis, "lmi_size": a.lmi_size, "n_vars": a.n_vars}))
    except (Infeasible, SolverFailed) as exc:
        checks.append(Check("hold_box", False, -np.inf, f"held loop (T_c = {hold:g} s): no certificate ({exc})"))
    claim = gamma_claim if gamma_claim is not None else g
    pts = certificate_points(plant.box, 2)
    with threadpool_limits(1):
        checks.extend(frozen_checks(plant, ctrl, pts, n_lam, n_tau, claim))
    import dataclasses

    me_rec = ModelError.from_any(model_error)
    cov = dataclasses.replace(coverage_for(plant, delay_rate=ANY, mismatch=mismatch, controller_rho=ControllerRho.COMMON),
                              hold=float(hold), model_error=None if me_rec is None else me_rec.to_dict())
    return Certificate(claim, g, checks, time.perf_counter() - t0, coverage=cov)

