"""High-level tasks behind the CLI: synthesise to a file, certify a file, the examples table."""

from __future__ import annotations

import time
from pathlib import Path

from lpvctrl.certify.certificate import Certificate, certify
from lpvctrl.model.controller import Controller, load_controller
from lpvctrl.model.plantfile import EXAMPLES, load_plant
from lpvctrl.paper.published import published_controller
from lpvctrl.lmi.solvers import CERTIFY_SOLVER, DEFAULT_SOLVER, check_solver
from lpvctrl.synth.pipeline import SynthesisResult, synthesize
from lpvctrl.options import AnalysisOptions, DelayRate, OptionError, Region, SynthesisOptions
from lpvctrl.options import parse_mismatch as _parse_mismatch

__all__ = ["synth_to_file", "certify_design", "certify_file", "examples_table", "certify_controller", "resolve_plant",
           "check_synthesis_options", "parse_delay_rate", "parse_mismatch", "mismatch_report"]


def _solver_flags(solver: str, certify_solver: str | None) -> None:
    for flag, name in (("--solver", solver), ("--certify-solver", certify_solver)):
        if name is None:
            continue
        try:
            check_solver(name)
        except ValueError as exc:
            raise ValueError(f"{flag}: {exc}") from None


def check_synthesis_options(mode: str, grid, solver: str, certify_solver: str | None) -> None:
    """Refuse, before any work, option combinations the synthesis would only find out later
    (mode and grid through :class:`lpvctrl.options.SynthesisOptions`; messages name the flags)."""
    try:
        SynthesisOptions(mode=mode, grid=grid)
    except OptionError as exc:
        raise ValueError(exc.for_flags()) from None
    _solver_flags(solver, certify_solver)


def parse_delay_rate(text) -> DelayRate:
    """--delay-rate: "grad" (tau_dot = grad tau . rho_dot), "any" (MATH §9.1) or a bound in [0, 1)
    (None: grad), as a :class:`lpvctrl.options.DelayRate`."""
    try:
        return DelayRate.parse("grad" if text is None else text)
    except OptionError as exc:
        raise ValueError(exc.for_flags()) from None


def parse_mismatch(text: str | None, s: int, params=()):
    """--mismatch D1,D2,...: one bound >= 0 per scheduling parameter (s of them), as a list."""
    try:
        m = _parse_mismatch(text, "mismatch", s, params)
    except OptionError as exc:
        raise ValueError(exc.for_flags()) from None
    return None if m is None else list(m)


def synth_to_file(plant: str, out: str | Path, *, options: SynthesisOptions | None = None, mode: str = "vertex",
                  grid: int | None = None, solver: str = DEFAULT_SOLVER, certify_solver: str | None = None,
                  condition: bool = True, progress: bool = True, delay_rate="grad", mismatch=None,
                  controller_rho: str = "own", certificate: str = "full",
                  certify_mismatch=None, model_error=None) -> SynthesisResult:
    """Synthesise for ``plant`` (name or file) and save the certified controller to ``out``.

    Nothing is written unless the certificate passes (CertificationError otherwise). The file
    carries the plant's full data and its sha256, which ``certify`` checks against.
    options: the typed :class:`lpvctrl.options.SynthesisOptions` (the command line's); without
    it they are parsed here from mode, grid, delay_rate, mismatch, controller_rho, certificate.
    mismatch: designed for in the synthesis (``--mismatch``); certify_mismatch: certified after
    a synthesis without it (a plant file's ``[design] mismatch``, as the robots' physical
    controllers are made: :func:`certify_design`), with ``controller_rho``. model_error: a
    :class:`lpvctrl.lmi.hold.ModelError` (a plant file's ``[design] model_error``) certified after
    a synthesis with a hold, by the held-loop certificate with the hold's mismatch
    (:func:`certify_model_error`, as ``sim.closedloop.physical_controller`` does); ValueError
    without a hold, before any solve."""
    from lpvctrl.atomic import check_output_path

    out = check_output_path(out, "--out", (".json",))
    if options is None:
        try:
            options = SynthesisOptions(mode=mode, grid=grid, delay_rate=delay_rate, mismatch=mismatch,
                                       controller_rho=controller_rho, certificate=certificate)
        except OptionError as exc:
            raise ValueError(exc.for_flags()) from None
    _solver_flags(solver, certify_solver)
    if model_error is not None and options.hold is None:
        raise ValueError("model_error: certified by the held-loop certificate only: expected a hold (--hold or the "
                         "plant file's design.hold_period), got none")
    p = load_plant(plant)
    res = synthesize(p, solver=solver, certify_solver=certify_solver, condition=condition, progress=progress,
                     **options.keywords())
    if model_error is not None:
        mm = options.hold_mismatch if options.hold_mismatch is not None else options.mismatch
        res.controller, res.certificate = certify_model_error(p, res.controller, options.hold, mm, model_error,
                                                              progress=progress)
    elif certify_mismatch is not None and any(certify_mismatch):
        res.controller, res.certificate = certify_design(p, res.controller, certify_mismatch, options.controller_rho,
                                                         options.delay_rate, progress=progress)
    res.controller = res.controller.with_plant(p)
    res.controller.save(out)
    return res


def certify_design(plant, ctrl: Controller, mismatch, controller_rho: str, delay_rate, progress: bool = False):
    """(controller, certificate): ``ctrl`` certified on the whole box for the scheduling mismatch
    ``mismatch`` (MATH §9.3) with ``controller_rho`` and ``delay_rate``; that certificate, its
    coverage and gamma replace the synthesis certificate (kept as ``info["certificate_synthesis"]``).
    CertificationError if it does not pass."""
    import sys

    from lpvctrl.synth.pipeline import CertificationError

    if progress:
        print(f"certificate with mismatch {list(mismatch)} (controllers on {controller_rho} rho, whole box) ...",
              file=sys.stderr, flush=True)
    c = certify(plant, ctrl, synthesis_points_per_axis=2, gamma_claim=None, delay_rate=delay_rate, region="box",
                mismatch=list(mismatch), controller_rho=controller_rho)
    if not c.passed:
        raise CertificationError(f"no certificate with mismatch {list(mismatch)}:\n" + c.summary(), None)
    return _certified_by(ctrl, c, mismatch=list(map(float, mismatch)), controller_rho=str(controller_rho)), c


def _certified_by(ctrl: Controller, c, **info) -> Controller:
    """``ctrl`` with the certificate ``c`` (made after its synthesis): its dict, coverage and gamma
    replace the synthesis's, which is kept as ``info["certificate_synthesis"]``."""
    import dataclasses

    info = dict(ctrl.info, certificate=c.to_dict(), coverage=c.coverage.to_dict(),
                certificate_synthesis=ctrl.info.get("certificate"), **info)
    return dataclasses.replace(ctrl, gamma=float(c.gamma_certified), info=info)


def certify_model_error(plant, ctrl: Controller, hold: float, mismatch, model_error, progress: bool = False):
    """(controller, certificate): ``ctrl`` (designed for the hold ``hold``) certified by the held-loop
    certificate with the plant-side ``mismatch`` (or None) and the norm-bounded ``model_error``
    (:func:`lpvctrl.certify.hold_certificate`); that certificate, its coverage and gamma replace the
    synthesis's (kept as ``info["certificate_synthesis"]``). CertificationError if it does not pass."""
    import sys

    from lpvctrl.certify.certificate import hold_certificate
    from lpvctrl.synth.pipeline import CertificationError

    me = model_error.to_dict() if hasattr(model_error, "to_dict") else dict(model_error)
    if progress:
        print(f"held-loop certificate with the model error (size {me['size']:g}, on {me['on']}; T_c = {hold:g} s) ...",
              file=sys.stderr, flush=True)
    c = hold_certificate(plant, ctrl, float(hold), mismatch=None if mismatch is None else list(mismatch), model_error=me)
    if not c.passed:
        raise CertificationError(f"no held-loop certificate with the model error {me}:\n" + c.summary(), None)
    return _certified_by(ctrl, c), c


def resolve_plant(ctrl: Controller, plant=None):
    """(Plant, one line saying which plant and its sha256) that ``ctrl`` is to be certified on.

    Without ``plant``: the plant data the controller carries (a file path it may once have
    recorded is never trusted). With ``plant`` (name, file or Plant): that plant, which must have
    the sha256 the controller records; a controller that carries no plant data (files written
    before plant data was embedded, the published gains) is certified on the named plant, said
    to be unverified. ValueError when the plant cannot be decided or does not match.
    """
    from lpvctrl.model.plantfile import plant_sha256

    if plant is None:
        if ctrl.plant_data is None:
            raise ValueError(
                f"controller for {ctrl.plant_name!r}: carries no plant data (written before controller files "
                f"embedded their plant), so there is no plant to certify it on; re-create it with "
                f"`lpvctrl synth PLANT --out FILE.json`, or name the plant with --plant PLANT (the plant "
                f"is then not verified against the controller)")
        p = ctrl.embedded_plant()
        return p, f"plant {p.name!r} sha256 {ctrl.plant_sha256} (embedded in the controller file)"
    p = load_plant(plant) if isinstance(plant, (str, Path)) else plant
    h = plant_sha256(p)
    if ctrl.plant_data is None:
        return p, (f"plant {p.name!r} sha256 {h} (given by --plant; unverified: the controller carries no "
                   f"plant hash to compare with)")
    if h != ctrl.plant_sha256:
        raise ValueError(
            f"--plant {plant if isinstance(plant, (str, Path)) else p.name}: sha256 {h[:16]}... is not the plant "
            f"this controller was designed for ({ctrl.plant_name!r}, sha256 {ctrl.plant_sha256[:16]}...); "
            f"omit --plant to certify on the plant the controller carries")
    return p, f"plant {p.name!r} sha256 {h} (given by --plant; matches the controller)"


def _plant_of(ctrl: Controller, plant):
    """The plant to certify ``ctrl`` on (see :func:`resolve_plant`; a recorded path is not trusted)."""
    return resolve_plant(ctrl, plant)[0]


def certify_controller(ctrl: Controller, plant=None, *, solver: str = CERTIFY_SOLVER, delay_rate="grad",
                       mismatch=None, controller_rho: str = "own", region: str = "box",
                       multiplier: str = "full", on_plant=None, functional: str = "jensen",
                       options: AnalysisOptions | None = None) -> Certificate:
    """Certify ``ctrl`` on ``plant`` (default: the plant data the controller carries, see
    :func:`resolve_plant`) with the analysis options of :func:`lpvctrl.certify.certify` (whole box
    by default): the typed ``options`` (the command line's), or else parsed here from
    delay_rate, mismatch, controller_rho, region, multiplier, functional. ``on_plant``: called
    with the line naming the plant and its sha256."""
    if options is None:
        options = AnalysisOptions(delay_rate=delay_rate, mismatch=mismatch, controller_rho=controller_rho,
                                  region=region, multiplier=multiplier, functional=functional)
    check_solver(solver)
    p, line = resolve_plant(ctrl, plant)
    if on_plant is not None:
        on_plant(line)
    from lpvctrl.lmi.synthesis import points_per_axis

    prov = ctrl.provenance
    k = points_per_axis(p, prov.mode, prov.grid)
    a = options
    return certify(p, ctrl, synthesis_points_per_axis=k, solver=solver, delay_rate=a.delay_rate, mismatch=a.mismatch,
                   controller_rho=a.controller_rho, region=a.region, multiplier=a.multiplier, functional=a.functional)


def mismatch_report(ctrl: Controller, plant=None, direction=None, *, at_gamma: float | None = None,
                    solver: str = CERTIFY_SOLVER, delay_rate="grad", controller_rho: str = "own",
                    region: str = "box", multiplier: str = "full", rtol: float = 0.01,
                    options: AnalysisOptions | None = None) -> dict:
    """gamma(dbar) at dbar = direction and the largest dbar = t * direction certified at
    ``at_gamma`` (default twice the nominal certified gamma with the same delay_rate and region):
    bisection on the common scale t (MATH §9.3; gamma(t dbar) is non-decreasing in t).
    options: the typed analysis options without the mismatch (else parsed from the keywords)."""
    from lpvctrl.lmi.analysis import analyze_controller, certificate_points, largest_mismatch
    from lpvctrl.lmi.solvers import Infeasible
    from lpvctrl.lmi.synthesis import points_per_axis

    if options is None:
        options = AnalysisOptions(delay_rate=delay_rate, controller_rho=controller_rho, region=region,
                                  multiplier=multiplier)
    a = options
    p = _plant_of(ctrl, plant)
    pts = None
    if a.region == Region.GRID:
        prov = ctrl.provenance
        pts = certificate_points(p.box, points_per_axis(p, prov.mode, prov.grid))
    kw = dict(region=a.region, delay_rate=a.delay_rate, controller_rho=a.controller_rho, multiplier=a.multiplier,
              solver=solver)
    g0 = analyze_controller(p, ctrl, pts, **kw).gamma
    try:
        r = analyze_controller(p, ctrl, pts, mismatch=direction, **kw)
        g_d = r.gamma if r.max_eig < 0 else None
    except Infeasible:
        g_d = None
    G = 2.0 * g0 if at_gamma is None else float(at_gamma)
    t, trail = largest_mismatch(p, ctrl, direction, G, rtol=rtol, points=pts, **kw)
    return {"gamma_nominal": g0, "dbar": list(map(float, direction)), "gamma_at_dbar": g_d, "at_gamma": G,
            "scale": t, "dbar_max": [t * float(d) for d in direction], "trail": trail, "params": list(p.params),
            "controller_rho": str(a.controller_rho), "delay_rate": a.delay_rate.to_json(), "region": str(a.region)}


def certify_file(path: str | None, *, plant: str | None = None, solver: str = CERTIFY_SOLVER,
                 published: str | None = None, on_plant=None, **options) -> Certificate:
    """Certify a saved controller file, or with ``published`` the paper's published gains (on
    the example plant of that name); options: those of :func:`certify_controller`."""
    if (path is None) == (published is None):
        raise ValueError("certify: give either a controller file or --published {unicycle|vtol}, not both or neither")
    try:
        check_solver(solver)
    except ValueError as exc:
        raise ValueError(f"--solver: {exc}") from None
    ctrl = published_controller(published) if published else load_controller(path)
    return certify_controller(ctrl, plant if plant is not None else (published or None), solver=solver,
                              on_plant=on_plant, **options)


def examples_table(out_dir: str | Path = "renders/controllers", *, solver: str = DEFAULT_SOLVER,
                   certify_solver: str = CERTIFY_SOLVER, published: bool = True, progress: bool = True,
                   cache_dir: str | Path | None = None, names=None) -> tuple[str, dict[str, Path]]:
    """Synthesise and certify the paper examples (vertex mode; ``names``, default both) and
    certify their published gains.

    Writes ``<out_dir>/<name>.json`` for each synthesised controller. With ``cache_dir`` the
    synthesis goes through :func:`lpvctrl.synth.cache.cached_synthesis` (a hit takes no solver time).
    Returns (printable table, {name: controller path}).
    """
    from lpvctrl.synth.cache import cached_synthesis

    rows, paths = [], {}
    examples = [n for n in EXAMPLES if not n.endswith("_physical")]  # the paper's examples
    if names is not None:
        bad = [n for n in names if n not in examples]
        if bad:
            raise ValueError(f"examples: unknown {bad}; expected some of {examples}")
    for name in (n for n in examples if names is None or n in names):
        t = time.perf_counter()
        path = Path(out_dir) / f"{name}.json"
        if cache_dir is not None:
            ctrl, _, hit = cached_synthesis(name, cache_dir, mode="vertex", solver=solver,
                                            certify_solver=certify_solver, progress=progress)
            ctrl.save(path)
            prov = ctrl.provenance
            cert, cond = prov.certificate, prov.conditioning
            rows.append((name, "synthesis (cached)" if hit else "synthesis (vertex)", prov.gamma_star,
                         prov.gamma_claimed, cert["gamma_certified"], time.perf_counter() - t, cert["passed"],
                         cond.get("max_gain"), cond.get("cond_I_minus_XY")))
        else:
            res = synth_to_file(name, path, solver=solver, certify_solver=certify_solver, progress=progress)
            c = res.certificate
            rows.append((name, "synthesis (vertex)", res.gamma_star, res.controller.provenance.gamma_claimed,
                         c.gamma_certified,
                         time.perf_counter() - t, c.passed, res.conditioning.get("max_gain"),
                         res.conditioning.get("cond_I_minus_XY")))
        paths[name] = path
        if published:
            t = time.perf_counter()
            c = certify_controller(published_controller(name), name, solver=certify_solver)
            rows.append((name, "published gains", None, None, c.gamma_certified, time.perf_counter() - t, c.passed,
                         published_controller(name).max_gain(), None))
    head = f"{'plant':9s} {'controller':19s} {'gamma*':>8s} {'claimed':>8s} {'certified':>9s} {'time s':>7s} " \
           f"{'certificate':>11s} {'max gain':>9s} {'cond(I-XY)':>10s}"
    f = lambda x, w, p=4: (f"{x:{w}.{p}f}" if x is not None else f"{'-':>{w}s}")  # noqa: E731
    lines = [head, "-" * len(head)]
    for nm, kind, gs, gc, gcert, dt, ok, mg, cn in rows:
        lines.append(f"{nm:9s} {kind:19s} {f(gs, 8)} {f(gc, 8)} {f(gcert, 9)} {dt:7.1f} "
                     f"{'PASSED' if ok else 'FAILED':>11s} {f(mg, 9, 1)} {f(cn, 10, 1)}")
    return "\n".join(lines), paths
