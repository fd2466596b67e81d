"""Diagnoses of a plant before its synthesis: what no controller of the class can fix.

A distributed controller certified on the whole box must in particular stabilise every frozen
modal plant at tau = 0 (MATH §1.5: x' = (A1 + A2) x + B2 u, y = (C21 + C22) x + D21 w with each
matrix M_a(rho) + lam M_b(rho)), so before any LMI is built :func:`check_plant` runs, at every
vertex of the box, at its centre and at both ends of the eigenvalue range:

* **stabilisability** of (A, B2) by the PBH test: every eigenvalue mu of A with Re mu >= 0 must
  have rank [A - mu I, B2] = n;
* **detectability** of (C2, A): rank [A - mu I; C2] = n for the same eigenvalues;
* **the delay bound against the delay-free time scale**: tau_bar times the fastest rate of the
  delay-free plant (the largest |eigenvalue| of A over those points) must stay below
  :data:`MAX_DELAY_SCALE`. Past it, the delay-dependent terms of the LMIs (tau_bar R,
  tau_bar^2 ...) span more decades than the SDP solvers resolve (about 1e-8 relative accuracy),
  and every solve ends "infeasible" whatever the controller could do.

The first failure is a :class:`PlantDiagnosis` (a ValueError) in one line naming the vertex, lam
and what fails. :func:`likely_cause` says, after an infeasible solve, which of these the plant
comes closest to.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from lpvctrl.options import DelayRate

__all__ = ["PlantDiagnosis", "Finding", "check_plant", "findings", "likely_cause", "MAX_DELAY_SCALE",
           "PBH_TOL"]

#: tau_bar * (fastest delay-free rate) above which the delay-dependent LMIs are out of the solvers' range
MAX_DELAY_SCALE = 1e4
#: relative singular-value threshold of the PBH rank tests
PBH_TOL = 1e-8
#: eigenvalues with Re >= -this (relative to the spectral radius) are checked by PBH
_MARGIN = 1e-9


class PlantDiagnosis(ValueError):
    """The plant cannot be controlled as asked; found before any solver runs."""


@dataclass(frozen=True)
class Finding:
    """One check at one point: kind ("stabilisable", "detectable", "delay scale"), where (rho,
    lam), margin (the normalised PBH singular value, or MAX_DELAY_SCALE / ratio; small = close to
    failing, < 1 for the delay scale and < PBH_TOL for PBH = fails) and a line."""

    kind: str
    rho: tuple[float, ...]
    lam: float
    margin: float
    line: str

    @property
    def fails(self) -> bool:
        return self.margin < (1.0 if self.kind == "delay scale" else PBH_TOL)


def _points(plant) -> list[np.ndarray]:
    pts = [np.asarray(v, float) for v in plant.box.vertices()]
    pts.append(0.5 * (plant.box.lower + plant.box.upper))
    return pts


def _where(plant, rho, lam) -> str:
    r = ", ".join(f"{n} = {v:g}" for n, v in zip(plant.params, rho))
    return f"at {r}, lambda = {lam:g}"


def findings(plant) -> list[Finding]:
    """Every check at every point (see the module docstring), the worst of each kind first."""
    out: list[Finding] = []
    lo, hi = plant.lam_range
    lams = sorted({float(lo), float(hi)})
    n = plant.n
    fastest, at = 0.0, None
    for rho, lam in itertools.product(_points(plant), lams):
        m = plant.modal(rho, lam)
        A = m["A1"] + m["A2"]
        B, C = m["B2"], m["C21"] + m["C22"]
        mu = np.linalg.eigvals(A)
        rad = float(np.max(np.abs(mu))) if mu.size else 0.0
        if rad > fastest:
            fastest, at = rad, (rho, lam)
        scale = max(1.0, float(np.linalg.norm(A, 2)))
        worst_s, worst_d = (np.inf, None), (np.inf, None)
        for e in mu:
            if e.real < -_MARGIN * max(rad, 1.0):
                continue  # a stable mode: no condition
            M = A - e * np.eye(n)
            ss = np.linalg.svd(np.hstack([M, B]), compute_uv=False)[-1] / max(scale, float(np.linalg.norm(B, 2)))
            sd = np.linalg.svd(np.vstack([M, C]), compute_uv=False)[-1] / max(scale, float(np.linalg.norm(C, 2)))
            if ss < worst_s[0]:
                worst_s = (ss, e)
            if sd < worst_d[0]:
                worst_d = (sd, e)
        where = _where(plant, rho, lam)
        if worst_s[1] is not None:
            e = worst_s[1]
            out.append(Finding("stabilisable", tuple(rho), lam, float(worst_s[0]),
                               f"(A, B2) is not stabilisable {where}: the mode at eigenvalue {_fmt_eig(e)} of the "
                               f"delay-free A = A1 + A2 is unstable and no input reaches it (PBH: rank [A - mu I, B2] "
                               f"< n = {n}, relative singular value {worst_s[0]:.2g})"))
        if worst_d[1] is not None:
            e = worst_d[1]
            out.append(Finding("detectable", tuple(rho), lam, float(worst_d[0]),
                               f"(C2, A) is not detectable {where}: the mode at eigenvalue {_fmt_eig(e)} of the "
                               f"delay-free A = A1 + A2 is unstable and no measurement sees it (PBH: rank "
                               f"[A - mu I; C2] < n = {n}, relative singular value {worst_d[0]:.2g})"))
    tb = float(plant.delay.tau_bar)
    if fastest > 0 and tb > 0:
        ratio = tb * fastest
        rho, lam = at
        out.append(Finding("delay scale", tuple(rho), lam, MAX_DELAY_SCALE / ratio,
                           f"delay.tau_bar = {tb:g} s is {ratio:.3g} times the delay-free plant's fastest time "
                           f"constant (1/|eigenvalue| = {1 / fastest:.3g} s {_where(plant, rho, lam)}), past the "
                           f"{MAX_DELAY_SCALE:g} the delay-dependent LMIs resolve; expected tau_bar <= "
                           f"{MAX_DELAY_SCALE / fastest:.3g} s"))
    out.sort(key=lambda f: f.margin)
    return out


def _fmt_eig(e: complex) -> str:
    return f"{e.real:.4g}" if abs(e.imag) < 1e-12 else f"{e.real:.4g}{e.imag:+.4g}j"


def check_plant(plant) -> None:
    """Raise :class:`PlantDiagnosis` with the first failing check, in one line, with what to do."""
    todo = {"stabilisable": "give B2 (matrices.B_a2) a column that drives that mode, or change A",
            "detectable": "measure that mode in C2 (matrices.C_a21), or change A",
            "delay scale": "lower delay.tau_bar, or rescale time (seconds to a slower unit)"}
    for f in findings(plant):
        if f.fails:
            raise PlantDiagnosis(f"plant {plant.name!r}: {f.line}; no controller of this class can fix it "
                                 f"({todo[f.kind]}; docs/plant-file.md)")


def likely_cause(plant, options: dict | None = None) -> str:
    """After an infeasible solve: the check the plant comes closest to failing, and the options
    that make the LMIs harder, in one line."""
    fs = findings(plant)
    hints = []
    opts = dict(options or {})
    if opts.get("mismatch") is not None and np.any(np.asarray(opts["mismatch"], float) > 0):
        hints.append(f"the mismatch {list(np.asarray(opts['mismatch'], float))} (try a smaller one)")
    if DelayRate.parse(opts.get("delay_rate") or "grad").is_any:
        hints.append("delay_rate 'any' (Q = 0: the most demanding delay coverage)")
    rates = plant.box.rate
    if np.any(~np.isfinite(rates)):
        hints.append("a parameter with no rate bound (P independent of it)")
    # near a failure: a PBH singular value below 1e-4, or tau_bar past a tenth of the scale ceiling
    near = [f for f in fs if f.margin < (10.0 if f.kind == "delay scale" else 1e-4)]
    if near:
        f = near[0]
        what = (f"closest to failing: {f.line}" if f.kind != "delay scale" else
                f"likely the delay bound: {f.line}")
    elif fs:
        f = fs[0]
        what = (f"no structural cause found (the closest check: {f.kind} {_where(plant, f.rho, f.lam)}, margin "
                f"{f.margin:.2g}); the performance weights, delay bound or rate bounds may make gamma unbounded")
    else:
        what = "no structural cause found; the delay bound or rate bounds may make gamma unbounded"
    return what + ("; options that make it harder: " + ", ".join(hints) if hints else "")
