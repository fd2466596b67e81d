"""argparse wiring for ``lpvctrl synth | certify | examples | delay-margin`` (no logic here)."""

from __future__ import annotations

import json

__all__ = ["add_parsers"]


def _cmd_synth(args) -> int:
    from lpvctrl.app.api import synth_to_file
    from lpvctrl.app.flags import check_outputs, synthesis_options_from_args
    from lpvctrl.model.plantfile import load_plant

    check_outputs(args, {"out": ".json"})
    p = load_plant(args.plant)
    # the plant file's [design] table gives the defaults, each flag overrides its option
    opts, post = synthesis_options_from_args(args, p)
    design = p.design
    used = [f"{k} = {getattr(design, k)!r}" for k in design.declared
            if getattr(args, k, None) is None and k not in ("hold_period", "model_error")]
    if "hold_period" in design.declared and args.hold is None:
        used.append(f"hold_period = {design.hold_period:g} s")
    model_error = design.model_error if opts.hold is not None else None
    if model_error is not None:
        used.append(f"model_error = {model_error.size:g} ({model_error.on})")
    if used:
        print(f"design options from {args.plant} [design]: {', '.join(used)} (flags override)", flush=True)
    if design.model_error is not None and model_error is None:
        print(f"design.model_error = {design.model_error.size:g} ({design.model_error.on}): not certified (the "
              "held-loop certificate covers it; --hold none asks for a continuous-time controller)", flush=True)
    res = synth_to_file(args.plant, args.out, options=opts, solver=args.solver, certify_solver=args.certify_solver,
                        condition=not args.no_condition, progress=not args.quiet, certify_mismatch=post,
                        model_error=model_error)
    print(res.summary())
    if res.certificate is not None and post:
        print("mismatch certificate (after the synthesis): " + res.certificate.summary().splitlines()[0])
    return 0


def _cmd_certify(args) -> int:
    import dataclasses

    from lpvctrl.app.api import certify_controller, mismatch_report, resolve_plant
    from lpvctrl.app.flags import analysis_options_from_args
    from lpvctrl.options import ControllerRho
    from lpvctrl.lmi.solvers import check_solver
    from lpvctrl.model.controller import load_controller
    from lpvctrl.paper.published import published_controller

    if (args.controller is None) == (args.published is None):
        raise ValueError("certify: give either a controller file or --published {unicycle|vtol}, not both or neither")
    try:
        check_solver(args.solver)
    except ValueError as exc:
        raise ValueError(f"--solver: {exc}") from None
    if args.at_gamma is not None and not args.at_gamma > 0:
        raise ValueError(f"--at-gamma: expected a positive gamma, got {args.at_gamma}")
    if args.at_gamma is not None and args.mismatch is None:
        raise ValueError("--at-gamma: needs --mismatch D1,D2,... (the direction of the largest mismatch)")
    ctrl = published_controller(args.published) if args.published else load_controller(args.controller)
    plant, line = resolve_plant(ctrl, args.plant if args.plant is not None else (args.published or None))
    a = analysis_options_from_args(args, plant)  # every rule (e.g. the Wirtinger functional's) before any solve
    print(line, flush=True)
    cert = certify_controller(ctrl, plant, solver=args.solver, options=a)
    print(cert.summary())
    if a.mismatch is not None:
        rep = mismatch_report(ctrl, plant, a.mismatch, at_gamma=args.at_gamma, solver=args.solver,
                              options=dataclasses.replace(a, mismatch=None))
        names = rep["params"]
        d = ", ".join(f"{n} {v:g}" for n, v in zip(names, rep["dbar"]))
        g = rep["gamma_at_dbar"]
        rho = "their own rho_i" if a.controller_rho == ControllerRho.OWN else "rho_bar"
        print(f"mismatch ({d}; controllers on {rho}, delay rate {a.delay_rate}, {a.region}): gamma(dbar) = "
              f"{'none found' if g is None else f'{g:.4f}'} (nominal {rep['gamma_nominal']:.4f})")
        dm = ", ".join(f"{n} {v:.4g}" for n, v in zip(names, rep["dbar_max"]))
        print(f"largest mismatch certified at gamma {rep['at_gamma']:.4f}: dbar = {dm} "
              f"(scale {rep['scale']:.4g} of the given direction, bisection to 1 %)")
    return 0 if cert.passed else 1


def _cmd_examples(args) -> int:
    from lpvctrl.app.api import check_synthesis_options, examples_table
    from lpvctrl.app.flags import check_outputs

    check_outputs(args, {}, directories=("out",))
    check_synthesis_options("vertex", None, args.solver, args.certify_solver)

    table, _ = examples_table(out_dir=args.out, solver=args.solver, certify_solver=args.certify_solver,
                              published=not args.no_published, progress=not args.quiet)
    print(table)
    return 0


def _matrix_arg(text: str, option: str, size: int | None = None):
    import numpy as np

    from lpvctrl.model.plantfile import _nested

    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{option}: expected a JSON matrix such as '[[-2, 0], [0, -1]]', got {text!r} ({exc.msg})") from None
    M = _nested(value, option, 2)
    if M.shape[0] != M.shape[1]:
        raise ValueError(f"{option}: expected a square matrix, got shape {M.shape}")
    if size is not None and M.shape[0] != size:
        raise ValueError(f"{option}: expected a {size} x {size} matrix (the size of --A), got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ValueError(f"{option}: expected finite entries, got NaN or inf")
    if M.shape[0] > 200:
        raise ValueError(f"{option}: expected at most a 200 x 200 matrix, got shape {M.shape}")
    return M


def _cmd_delay_margin(args) -> int:
    import numpy as np

    from lpvctrl.lmi.analysis import max_delay

    A = _matrix_arg(args.A, "--A")
    Ad = _matrix_arg(args.Ad, "--Ad", A.shape[0])
    for name, v, lo in (("--hi", args.hi, 0.0), ("--tol", args.tol, 0.0)):
        if not (np.isfinite(v) and v > lo):
            raise ValueError(f"{name}: expected a positive finite number, got {v}")
    if args.tol >= args.hi:
        raise ValueError(f"--tol: expected a tolerance smaller than --hi = {args.hi}, got {args.tol}")
    tau = max_delay(A, Ad, hi=args.hi, tol=args.tol, functional=args.functional)
    if tau <= 0:
        # bisection from lo = 0 found nothing: no delay tau > 0 is certified
        abscissa = float(np.max(np.linalg.eigvals(A + Ad).real))
        why = "the system is unstable without delay" if abscissa >= 0 else "the LMI certifies no tau > 0"
        print(f"no delay is certified: {why} (max Re eig(A + Ad) = {abscissa:.4g}); "
              f"the delay-dependent LMI (§3.3) fails for every tau in (0, {args.hi:g}] tried")
        return 1
    if tau >= args.hi:
        print(f"every delay up to tau = {args.hi:g} (--hi, the end of the search) is certified by the delay-dependent "
              f"LMI (§3.3, {args.functional} functional); the margin may be larger: raise --hi")
        return 0
    print(f"largest delay certified by the delay-dependent LMI (§3.3, {args.functional} functional): tau = {tau:.6g}")
    return 0


def add_parsers(sub) -> None:
    """Register the synthesis and certificate commands on ``sub`` (argparse subparsers)."""
    from lpvctrl.app import flags
    from lpvctrl.lmi.defaults import CERTIFY_SOLVER, DEFAULT_SOLVER

    s = sub.add_parser("synth", help="synthesise and certify a distributed controller, save it as JSON",
                       description="Synthesise and certify a distributed controller for a plant file. The plant "
                                   "file's optional [design] table (delay_rate, mismatch, controller_rho, "
                                   "hold_period, hold_iter, model_error; docs/plant-file.md) gives the defaults; flags override them.")
    s.add_argument("plant", help="an example name (unicycle, vtol) or a path to a plant file (.toml)")
    s.add_argument("--solver", default=DEFAULT_SOLVER, help=f"SDP solver for the synthesis (default {DEFAULT_SOLVER})")
    s.add_argument("--certify-solver", default=None,
                   help=f"SDP solver for the certificate's analysis LMI (default {CERTIFY_SOLVER} for the full "
                        f"certificate, SDPA for the fast one)")
    s.add_argument("--no-condition", action="store_true",
                   help="skip the conditioning pass (MATH §4.7): one solve instead of two, larger gains")
    flags.add_synthesis_arguments(s)  # --mode --grid --certificate --delay-rate --mismatch --controller-rho
    s.add_argument("--out", required=True, help="controller file to write (JSON)")
    s.add_argument("--quiet", action="store_true", help="no solver progress on stderr")
    s.set_defaults(func=_cmd_synth)

    c = sub.add_parser("certify", help="re-check a saved controller (or the paper's published one)")
    c.add_argument("controller", nargs="?", help="controller file (JSON)")
    c.add_argument("--published", choices=("unicycle", "vtol"), help="certify the paper's published gains instead")
    c.add_argument("--plant", default=None, help="plant name or file (default: the one recorded in the controller)")
    c.add_argument("--solver", default=CERTIFY_SOLVER, help=f"SDP solver for the analysis LMI (default {CERTIFY_SOLVER})")
    c.add_argument("--at-gamma", type=float, default=None, metavar="G",
                   help="gamma for the largest mismatch (default: twice the nominal certified gamma)")
    flags.add_analysis_arguments(c)  # --delay-rate --mismatch --controller-rho --region --functional
    c.set_defaults(func=_cmd_certify)

    e = sub.add_parser("examples", help="synthesise and certify both paper examples; print the table")
    e.add_argument("--out", default="renders/controllers", help="folder for the controller files")
    e.add_argument("--solver", default=DEFAULT_SOLVER)
    e.add_argument("--certify-solver", default=CERTIFY_SOLVER)
    e.add_argument("--no-published", action="store_true", help="skip certifying the published gains")
    e.add_argument("--quiet", action="store_true")
    e.set_defaults(func=_cmd_examples)

    d = sub.add_parser("delay-margin", help="largest constant delay certified for x' = A x + Ad x(t - tau)")
    d.add_argument("--A", required=True, help="JSON matrix, e.g. '[[-2, 0], [0, -0.9]]'")
    d.add_argument("--Ad", required=True, help="JSON matrix, e.g. '[[-1, 0], [-1, -1]]'")
    d.add_argument("--hi", type=float, default=10.0, help="upper end of the bisection (default 10)")
    d.add_argument("--tol", type=float, default=1e-3, help="bisection tolerance (default 1e-3)")
    flags.add_functional_arguments(d)
    d.set_defaults(func=_cmd_delay_margin)
