"""The command line's flags, declared once per group from the option types (:mod:`lpvctrl.options`).

Each group is a pair: ``add_*_arguments(ap)`` declares its flags on an argparse parser (or
argument group), ``*_from_args(args, ...)`` turns the parsed namespace into the typed option
(a refusal is one ``ValueError`` naming the flag, what was expected and what was given). The
same pairs serve ``lpvctrl`` (``lpvctrl.app.cli_*``) and ``python -m sim.*``, so a flag has one
name, one help text and one default wherever it appears (``tests/test_options.py`` compares
the ``--help`` of the commands):

=====================  ==========================================================  =========================
group                  flags                                                       used by
=====================  ==========================================================  =========================
delay rate             ``--delay-rate``                                            synth, certify
functional             ``--functional``                                            certify, delay-margin,
                                                                                   tighten
controller rho         ``--controller-rho``                                        synth, certify, simulate
mismatch               ``--mismatch``                                              synth, certify
analysis               ``--region``, ``--functional`` (+ the three above)          certify
synthesis              ``--mode``, ``--grid``, ``--certificate`` (+ the three)     synth
exchange               ``--exchange-period``, ``--transport-delay``,               simulate, sim.closedloop,
                       ``--packet-loss``, ``--max-losses``, ``--jitter``,          sim.render, sim.envs.evaluate
                       ``--exchange-seed``
run                    ``--seed``, ``--rerun``                                     simulate, sim.closedloop,
                                                                                   sim.render
=====================  ==========================================================  =========================

Output paths: :func:`check_outputs` checks every output flag of a command before any work
(:func:`lpvctrl.atomic.check_output_path`), and that no two name the same file.

Light on purpose (argparse and :mod:`lpvctrl.options`; the network simulator's types only in
:func:`exchange_from_args`): ``lpvctrl --help`` builds every parser.
"""

from __future__ import annotations

import math

from lpvctrl.options import (GRAD, AnalysisOptions, CertificateKind, ControllerRho, DelayRate, Functional, Mode,
                             OptionError, Region, SynthesisOptions, parse_mismatch)

__all__ = ["add_delay_rate_arguments", "delay_rate_from_args", "add_controller_rho_arguments",
           "controller_rho_from_args", "add_mismatch_arguments", "mismatch_from_args", "add_functional_arguments",
           "add_analysis_arguments", "analysis_options_from_args", "add_synthesis_arguments",
           "synthesis_options_from_args", "hold_from_args", "add_exchange_arguments", "exchange_from_args", "add_seed_arguments",
           "add_rerun_arguments", "check_outputs", "EXCHANGE_FLAGS"]


def _flags_error(exc: OptionError) -> ValueError:
    return ValueError(exc.for_flags())


def _choices(cls) -> tuple[str, ...]:
    return tuple(str(m) for m in cls)


# ----------------------------------------------------------------------------- delay rate
def add_delay_rate_arguments(ap) -> None:
    """``--delay-rate grad|any|D`` (default None: the command's default, see the help)."""
    ap.add_argument("--delay-rate", default=None, metavar="grad|any|D",
                    help="what the certificate assumes about the delay's rate: grad: tau_dot = grad tau . rho_dot; "
                         "any: Q = 0, any delay rate incl. sample-and-hold (MATH §9.1); D: |tau_dot| <= D < 1 "
                         "(default: the plant file's design.delay_rate in synth, else grad)")


def delay_rate_from_args(args, default: DelayRate = GRAD) -> DelayRate:
    """The parsed ``--delay-rate``, or ``default`` where it was not given."""
    if args.delay_rate is None:
        return DelayRate.parse(default)
    try:
        return DelayRate.parse(args.delay_rate, "delay_rate")
    except OptionError as exc:
        raise _flags_error(exc) from None


# ----------------------------------------------------------------------------- controller rho
def add_controller_rho_arguments(ap) -> None:
    """``--controller-rho own|common`` (default None: the command's default, see the help)."""
    ap.add_argument("--controller-rho", choices=_choices(ControllerRho), default=None,
                    help="with a scheduling mismatch (--mismatch, --rho-mismatch; MATH §9.3): own: each "
                         "controller runs on its agent's rho_i (the physical case); common: on the shared rho_bar "
                         "(default: the plant file's design.controller_rho in synth, else own)")


def controller_rho_from_args(args, default: ControllerRho = ControllerRho.OWN) -> ControllerRho:
    return ControllerRho.parse(default if args.controller_rho is None else args.controller_rho)


# ----------------------------------------------------------------------------- mismatch
def add_mismatch_arguments(ap) -> None:
    """``--mismatch D1,D2,...``: one bound per scheduling parameter."""
    ap.add_argument("--mismatch", default=None, metavar="D1,D2,...",
                    help="per-agent scheduling mismatch |rho_ij - rho_bar_j| <= Dj, one bound per parameter "
                         "(MATH §9.3). synth: designed for (the S-procedure scalar line-searched); without it a "
                         "plant file's design.mismatch is certified on the whole box after a synthesis without "
                         "mismatch (as the robots' physical controllers). certify: prints gamma(dbar) and the "
                         "largest dbar in this direction certified at --at-gamma")


def mismatch_from_args(args, plant) -> tuple[float, ...] | None:
    try:
        return parse_mismatch(args.mismatch, "mismatch", plant.s, plant.params)
    except OptionError as exc:
        raise _flags_error(exc) from None


# ----------------------------------------------------------------------------- analysis
def add_functional_arguments(ap) -> None:
    """``--functional jensen|wirtinger``."""
    ap.add_argument("--functional", choices=_choices(Functional), default=str(Functional.JENSEN),
                    help="the Lyapunov-Krasovskii functional of the LMI (certify: the whole-box analysis; "
                         "delay-margin: the delay-dependent LMI; tighten: both V-K steps and the final "
                         "certificate): jensen (Theta_het, default) or wirtinger (augmented with the integrals of "
                         "the state, Wirtinger's inequality and the reciprocally convex lemma: tighter, 5-25x "
                         "slower; delay rate grad only, no mismatch)")


def add_analysis_arguments(ap) -> None:
    """The analysis options of a fixed controller's certificate: delay rate, mismatch, controller
    rho, region, functional."""
    add_delay_rate_arguments(ap)
    add_mismatch_arguments(ap)
    add_controller_rho_arguments(ap)
    ap.add_argument("--region", choices=_choices(Region), default=str(Region.BOX),
                    help="box: certificate on the whole box (default); grid: on a grid 4x finer than the synthesis")
    add_functional_arguments(ap)


def analysis_options_from_args(args, plant) -> AnalysisOptions:
    """The :class:`lpvctrl.options.AnalysisOptions` of the parsed flags (checked against ``plant``)."""
    try:
        return AnalysisOptions(delay_rate=delay_rate_from_args(args), mismatch=mismatch_from_args(args, plant),
                               controller_rho=controller_rho_from_args(args), region=args.region,
                               functional=args.functional).check_plant(plant)
    except OptionError as exc:
        raise _flags_error(exc) from None


# ----------------------------------------------------------------------------- synthesis
def add_synthesis_arguments(ap) -> None:
    """What shapes a synthesis: mode, grid, certificate kind and the design options (delay
    rate, mismatch, controller rho; their defaults from the plant file's [design])."""
    ap.add_argument("--mode", choices=_choices(Mode), default=str(Mode.VERTEX),
                    help="vertex: LMIs at the box vertices, exact for the multi-affine LMI (default); grid: on a grid")
    ap.add_argument("--grid", type=int, default=None, metavar="K",
                    help="grid points per parameter axis in grid mode (default: 50 points in all, as the paper)")
    ap.add_argument("--certificate", choices=_choices(CertificateKind), default=str(CertificateKind.FULL),
                    help="full: whole-box analysis, grid cross-check, LMI re-checks, frozen spectra (default); "
                         "fast: the synthesis LMI re-checked at the vertices and one small whole-box analysis "
                         "solve for the tight gamma, no grid cross-check; claim: the synthesis's own gamma proved "
                         "on the whole box without a solver. fast and claim: vertex-exact plants, "
                         "--delay-rate grad, no --mismatch")
    add_delay_rate_arguments(ap)
    add_mismatch_arguments(ap)
    add_controller_rho_arguments(ap)
    ap.add_argument("--hold", default=None, metavar="T_C|none",
                    help="the controllers' zero-order hold of u, s: the synthesis starts from the continuous-time "
                         "design and its certificate is the held-loop one (needs delay rate any; MATH 9.1 and "
                         "lpvctrl.lmi.hold); none: a continuous-time controller (default: the plant file's "
                         "design.hold_period, else none)")
    ap.add_argument("--hold-iter", type=int, default=None, metavar="K",
                    help="V-K rounds on the held loop after the start (each a whole-box solve; default: the plant "
                         "file's design.hold_iter, else 0)")


def hold_from_args(args, design) -> float | None:
    """``--hold``: a period > 0 (s), ``none``, or the plant file's ``design.hold_period``."""
    text = getattr(args, "hold", None)
    if text is None:
        return design.hold_period
    if str(text).strip().lower() == "none":
        return None
    try:
        h = float(text)
    except ValueError:
        h = float("nan")
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"--hold: expected a control period > 0 in seconds or 'none', got {text!r}")
    return h


def synthesis_options_from_args(args, plant) -> tuple[SynthesisOptions, tuple[float, ...] | None]:
    """(the :class:`lpvctrl.options.SynthesisOptions` of the parsed flags over the plant file's
    ``[design]`` defaults, the mismatch to certify after the synthesis: the design's where no
    ``--mismatch`` was given and no hold covers it, else None). With a hold (``--hold`` or
    ``design.hold_period``) the design's mismatch is the hold stage's plant-side mismatch
    (``hold_mismatch``), as the robots' physical controllers are made
    (:meth:`lpvctrl.model.plantopts.DesignOptions.synthesis_options`)."""
    design = plant.design
    hold = hold_from_args(args, design)
    it = getattr(args, "hold_iter", None)
    if it is not None and hold is None:
        raise ValueError(f"--hold-iter: only with a hold (--hold or the plant file's design.hold_period), got --hold-iter {it}")
    try:
        mismatch = mismatch_from_args(args, plant)
        kw: dict = {}
        post = design.mismatch if mismatch is None else None
        if hold is not None:
            kw.update(hold=hold, hold_iter=design.hold_iter if it is None else it)
            if post is not None and any(post):
                kw["hold_mismatch"], post = post, None
        opts = SynthesisOptions(mode=args.mode, grid=args.grid, delay_rate=delay_rate_from_args(args, design.delay_rate),
                                mismatch=mismatch, controller_rho=controller_rho_from_args(args, design.controller_rho),
                                certificate=args.certificate, **kw).check_plant(plant)
    except OptionError as exc:
        raise _flags_error(exc) from None
    return opts, post


# ----------------------------------------------------------------------------- exchange
#: the exchange flags (dest, flag): all but --exchange-period describe a sampled exchange
EXCHANGE_FLAGS = (("transport_delay", "--transport-delay"), ("packet_loss", "--packet-loss"),
                  ("max_losses", "--max-losses"), ("jitter", "--jitter"), ("exchange_seed", "--exchange-seed"))


def add_exchange_arguments(ap) -> None:
    """The sampled neighbour exchange (MATH §9.1), one group, the same in the network simulator
    (``lpvctrl simulate``) and the physics runs (``python -m sim.*``)."""
    g = ap.add_argument_group("sampled exchange (MATH 9.1: certified by tau_bar_eff = max tau_c + J + (K+1) H)")
    g.add_argument("--exchange-period", default=None, metavar="H|continuous",
                   help="agents broadcast every H s and a receiver uses the newest delivered round; continuous: "
                        "the idealised continuous link (default: the engine's own: continuous in lpvctrl "
                        "simulate; a round every 0.05 s, a multiple of the 10 ms control period, in the physics "
                        "runs of python -m sim.*)")
    g.add_argument("--transport-delay", "--transport", dest="transport_delay", type=float, default=None,
                   metavar="TAU_C", help="constant transport delay of a round, s (default: the plant's tau(rho_bar) "
                                         "at the send time)")
    g.add_argument("--packet-loss", type=float, default=None, metavar="P",
                   help="probability that a round is lost (for the whole network; default 0)")
    g.add_argument("--max-losses", type=int, default=None, metavar="K",
                   help="at most K rounds lost in a row (needed with --packet-loss)")
    g.add_argument("--jitter", type=float, default=None, metavar="J",
                   help="extra transport delay of a round, uniform in [0, J] s (default 0)")
    g.add_argument("--exchange-seed", type=int, default=None, metavar="SEED",
                   help="seed of the losses and the jitter (default: --seed)")


def _exchange_period(text) -> float | None:
    """--exchange-period: a positive number of seconds, or "continuous" (None)."""
    if isinstance(text, str) and text.strip().lower() == "continuous":
        return None
    try:
        h = float(text)
    except (TypeError, ValueError):
        h = None
    if h is None or not (math.isfinite(h) and h > 0):
        raise ValueError(f"--exchange-period: expected a positive number of seconds or 'continuous', given {text!r}")
    return h


def exchange_from_args(args, default_period: float | None):
    """The exchange of the parsed flags: an ``lpvctrl.netsim.signals.SampledExchange``, or None
    for the continuous link. default_period: the engine's period where ``--exchange-period`` was
    not given (None: continuous). The seed: ``--exchange-seed``, else ``--seed``."""
    period = default_period if args.exchange_period is None else _exchange_period(args.exchange_period)
    given = {flag: getattr(args, dest, None) for dest, flag in EXCHANGE_FLAGS}
    if period is None:
        named = [f for f, v in given.items() if v is not None]
        if named:
            raise ValueError(f"{', '.join(named)}: need a sampled exchange (--exchange-period H, the exchange they "
                             f"describe), given a continuous link")
        return None
    for flag, v, lo, hi in (("--transport-delay", given["--transport-delay"], 0.0, math.inf),
                            ("--packet-loss", given["--packet-loss"], 0.0, 1.0),
                            ("--jitter", given["--jitter"], 0.0, math.inf)):
        if v is not None and not (math.isfinite(v) and lo <= v <= hi):
            want = "a non-negative finite number" if hi == math.inf else f"a number in [{lo:g}, {hi:g}]"
            raise ValueError(f"{flag}: expected {want}, given {v}")
    K = given["--max-losses"]
    if K is not None and K < 0:
        raise ValueError(f"--max-losses: expected a non-negative integer, given {K}")
    P = given["--packet-loss"] or 0.0
    if K is None:
        if P > 0:
            raise ValueError(f"--max-losses: --packet-loss {P} needs --max-losses K (at most K rounds lost in a row; "
                             "the certified bound tau_bar_eff = max tau_c + J + (K + 1) H needs it)")
        K = 0
    from lpvctrl.netsim.signals import SampledExchange

    seed = given["--exchange-seed"] if given["--exchange-seed"] is not None else getattr(args, "seed", 0)
    return SampledExchange(period, transport=given["--transport-delay"], packet_loss=P, max_losses=K,
                           jitter=given["--jitter"] or 0.0, seed=seed)


# ----------------------------------------------------------------------------- a run
def add_seed_arguments(ap) -> None:
    ap.add_argument("--seed", type=int, default=0,
                    help="seed of the run's random draws: initial state, switching and (without --exchange-seed) "
                         "the exchange's losses and jitter (default 0)")


def add_rerun_arguments(ap) -> None:
    ap.add_argument("--rerun", default=None, metavar="FILE.rrd", help="also write a rerun recording of the run")


# ----------------------------------------------------------------------------- outputs
def check_outputs(args, outputs: dict, *, directories: tuple[str, ...] = ()) -> None:
    """Check every output location of a command before any work: ``outputs`` {dest: suffix or
    suffixes} for file outputs, ``directories`` the dests of folder outputs (the flag is
    ``--dest-with-dashes``; None values are skipped). Two outputs naming one file are refused.
    ValueError naming the flag (:func:`lpvctrl.atomic.check_output_path`)."""
    from pathlib import Path

    from lpvctrl.atomic import check_output_path

    seen: dict = {}
    for dest, suffix in outputs.items():
        path = getattr(args, dest, None)
        if path is None:
            continue
        flag = "--" + dest.replace("_", "-")
        check_output_path(path, flag, (suffix,) if isinstance(suffix, str) else tuple(suffix))
        key = Path(path).resolve()
        if key in seen:
            raise ValueError(f"{flag}: expected a file other than {seen[key]}, got the same {str(path)!r}")
        seen[key] = flag
    for dest in directories:
        path = getattr(args, dest, None)
        if path is not None:
            check_output_path(path, "--" + dest.replace("_", "-"), directory=True)
