"""A fast whole-box certificate of a synthesised controller (issue 10, speed).

The chain of MATH §4.6 proves the synthesis's claimed gamma on the whole box without a solver:
the synthesis LMI L is multi-affine in (rho, rho_dot, lam), so L < 0 re-checked with numpy at
the vertices of box x rate box x [lam_min, lam_max] holds on the whole box, and the congruence
by the constant Z turns it into Theta < 0 (the LKF mapped back), which ``lkf_transfer`` checks
numerically on a grid. The tight whole-box gamma then comes from one small solve: by default the
analysis LMI in its reduced form (lpvctrl.lmi.analysis, form="reduced") at the vertices with the
multi-convexity conditions (``tight="box"``: 145 variables and 21-row LMIs for the VTOL, 1.4 s),
or the lifted analysis LMI (lpvctrl.lmi.lifted, ``tight="lifted"``: 377 variables, about 6 s,
sometimes a little tighter: it is what the V-K iteration uses). The frozen spectra (a sanity
bound, not part of the proof) are computed in one batched eigenvalue call.

:func:`fast_certificate` is a separate function the project's :func:`lpvctrl.certify.certify`
orchestration can call; it returns the same :class:`Certificate`.
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from lpvctrl.certify.certificate import (
    Certificate, Check, _check_lkf_transfer, _check_synthesis_lmi, coverage_for, frozen_checks,
)
from lpvctrl.lmi.analysis import certificate_points
from lpvctrl.model.controller import Controller

__all__ = ["fast_certificate"]


def fast_certificate(plant, ctrl: Controller, values: dict, *, tight: bool | str = True, factor: int = 4,
                     n_lam: int = 9, n_tau: int = 5, solver: str = "SDPA") -> Certificate:
    """Whole-box certificate of a vertex-synthesised controller from its synthesis ``values``.

    Checks: ``synthesis_lmi`` at the vertices (proves gamma_claimed on the whole box, solver-free);
    ``lkf_transfer`` on the certificate grid (the LKF mapped back satisfies Theta, solver-free);
    with ``tight`` (True or "box": ``analysis_box``, the reduced analysis LMI at the vertices plus
    multi-convexity; "lifted": ``analysis_lifted``), gamma minimised on the whole box, re-checked
    with numpy; then the batched frozen spectra and the frozen peak. gamma_certified: the tight
    gamma or gamma_claimed (tight=False). Only for the synthesis's own options (delay rate from the
    gradient, no mismatch) and a plant whose synthesis LMI is multi-affine (AssumptionError
    otherwise). solver: the first solver of the tight step (the other of SDPA and
    Clarabel is its fallback for the box form)."""
    from lpvctrl.lmi.synthesis import check_vertex_exactness

    t0 = time.perf_counter()
    ctrl.check_plant(plant)
    check_vertex_exactness(plant)  # the vertex re-check proves the whole box only for a multi-affine L
    prov = ctrl.provenance
    if not prov.delay_rate.is_grad:
        raise ValueError(f"fast_certificate: expected a controller synthesised with delay_rate 'grad', "
                         f"got {prov.delay_rate!r}")
    verts = plant.box.vertices()
    pts = certificate_points(plant.box, 2, factor)
    checks = [_check_synthesis_lmi(plant, values, verts)]
    g_syn = float(prov.gamma_claimed if prov.gamma_claimed is not None else ctrl.gamma)
    checks.append(_check_lkf_transfer(plant, ctrl, values, pts, prov.factorization, g_syn))
    g_cert = float(ctrl.gamma)
    mode = {True: "box", False: None}.get(tight, tight)
    if mode not in ("box", "lifted", None):
        raise ValueError(f"tight: expected True, False, 'box' or 'lifted', got {tight!r}")
    if mode == "lifted":
        from lpvctrl.lmi.lifted import analyze_whole_box
        from lpvctrl.lmi.solvers import SolverFailed

        try:
            a = analyze_whole_box(plant, ctrl, solver=solver)
            ok = a.max_eig < 0 and a.gamma <= ctrl.gamma * (1 + 1e-6)
            checks.append(Check("analysis_lifted", ok, -a.max_eig,
                                f"gamma {a.gamma:.4f} on the whole box: lifted LMI at {a.n_lmis} vertex LMIs "
                                f"({a.status}, {a.seconds:.2f} s); max eig re-checked {a.max_eig:.2e}",
                                {"gamma": a.gamma, "max_eig": a.max_eig, "seconds": a.seconds}))
            if ok:
                g_cert = a.gamma
        except SolverFailed as exc:
            checks.append(Check("analysis_lifted", False, -np.inf, f"no lifted certificate: {exc}"))
    elif mode == "box":
        from lpvctrl.certify.certificate import _check_analysis

        # the other solver only when the first gives no valid certificate (a numpy-valid answer
        # flagged inaccurate is kept: certify's retry for a possibly smaller gamma costs a solve)
        other = "CLARABEL" if solver.upper() == "SDPA" else "SDPA"
        chk, g = _check_analysis(plant, ctrl, None, ctrl.gamma, solver, region="box", name="analysis_box",
                                 fallback=())
        if not chk.passed:
            chk, g = _check_analysis(plant, ctrl, None, ctrl.gamma, other, region="box", name="analysis_box",
                                     fallback=())
        checks.append(chk)
        if chk.passed and g is not None:
            g_cert = g
    with threadpool_limits(1):
        checks.extend(frozen_checks(plant, ctrl, pts, n_lam, n_tau, g_cert))
    cov = coverage_for(plant, region="whole box")
    return Certificate(ctrl.gamma, g_cert, checks, time.perf_counter() - t0, coverage=cov)
