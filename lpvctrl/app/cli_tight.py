"""argparse wiring for ``lpvctrl tighten`` (V-K iteration, MATH §9.4) and ``lpvctrl vk-figure``."""

from __future__ import annotations

from pathlib import Path

__all__ = ["add_parsers", "vk_figure"]


def _cmd_tighten(args) -> int:
    from lpvctrl.model.controller import load_controller
    from lpvctrl.synth.vk import tighten

    from lpvctrl.app.flags import check_outputs

    check_outputs(args, {"out": ".json", "figure": ".png"})
    out, fig = Path(args.out), (Path(args.figure) if args.figure else None)
    if not 0 < args.rtol < 1:
        raise ValueError(f"--rtol: expected a number in (0, 1), got {args.rtol}")
    if args.max_iter < 1:
        raise ValueError(f"--max-iter: expected a positive integer, got {args.max_iter}")
    ctrl = load_controller(args.controller)
    from lpvctrl.app.api import resolve_plant

    plant, _ = resolve_plant(ctrl, args.plant)  # the plant the controller carries, not a recorded path
    res = tighten(plant, ctrl, rtol=args.rtol, max_iter=args.max_iter, solver=args.solver,
                  certificate=not args.no_certificate, progress=not args.quiet, functional=args.functional)
    print(res.summary())
    if not res.passed:
        print("lpvctrl: the tightened controller failed a check; nothing written")
        return 1
    res.controller.save(out)
    if fig is not None:
        from lpvctrl.atomic import save_figure

        cov = _coverage_text(res.controller.info)
        save_figure(vk_figure({plant.name: [(Path(out).stem, res.vk.gammas)]}, {plant.name: cov}), fig)
    return 0


def _cmd_vk_figure(args) -> int:
    from lpvctrl.atomic import save_figure

    from lpvctrl.app.flags import check_outputs

    check_outputs(args, {"out": ".png"})
    out = Path(args.out)
    curves, covers = {}, {}
    for path in args.controllers:
        from lpvctrl.model.controller import load_controller, record_note

        ctrl = load_controller(path)  # every field checked, and its gains and record against its content hash
        d = ctrl.to_dict()
        g = d.get("info", {}).get("vk", {}).get("gammas")
        if not g:
            raise ValueError(f"controller file {path}: info.vk.gammas: expected the V-K curve of a tightened "
                             f"controller (lpvctrl tighten), got none")
        name = d.get("plant", path)
        curves.setdefault(name, []).append((Path(path).stem, g))  # several files per plant: one line each
        covers.setdefault(name, set()).add(_coverage_text(d.get("info", {})) + f" [{record_note(ctrl)}]")
    save_figure(vk_figure(curves, {n: " | ".join(sorted(c)) for n, c in covers.items()}), out)
    print(f"wrote {out}")
    return 0


def _coverage_text(info: dict) -> str:
    """What a tightened controller's certificate covers, one line (from its file: untrusted)."""
    from lpvctrl.certify.certificate import Coverage

    cov = info.get("coverage") or (info.get("certificate") or {}).get("coverage")
    if not cov:
        return "coverage: not recorded in the file"
    try:
        return "covers: " + "; ".join(Coverage.from_dict(cov).lines())
    except (TypeError, ValueError, KeyError) as exc:
        return f"coverage: unreadable in the file ({exc})"


def vk_figure(curves: dict, coverage: dict | None = None):
    """Whole-box gamma per V-K round: one panel per plant, one line per tightened controller, and
    under each panel what the certificates cover.

    curves: plant name -> list of (label, gammas per round); coverage: plant name -> one line."""
    import textwrap

    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    coverage = coverage or {}
    fig = Figure(figsize=(4.6 * len(curves), 4.4), layout="constrained")
    axes = fig.subplots(1, len(curves), squeeze=False)[0]
    for ax, (name, lines) in zip(axes, curves.items()):
        for label, g in lines:
            ax.plot(range(len(g)), g, "o-", ms=3,
                    label=f"{label}: {g[0]:.4g} -> {g[-1]:.4g} ({100 * (1 - g[-1] / g[0]):.0f} % lower)")
        cov = coverage.get(name, "coverage: not given")
        ax.set_xlabel("V-K round (0: the starting controller)\n\n" + textwrap.fill(cov, 62), fontsize=7)
        ax.set_ylabel("whole-box certified gamma")
        ax.set_title(name)
        ax.legend(fontsize=7)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    return fig


def add_parsers(sub) -> None:
    from lpvctrl.app import flags

    t = sub.add_parser("tighten", help="lower a controller's certified gamma by V-K iteration (whole-box LMI)")
    t.add_argument("controller", help="controller file (JSON), e.g. from lpvctrl synth")
    t.add_argument("--out", required=True, help="tightened controller file to write (JSON)")
    t.add_argument("--plant", default=None, help="plant name or file (default: the one recorded in the controller)")
    t.add_argument("--rtol", type=float, default=1e-3, help="stop when a round lowers gamma by less (default 0.001)")
    t.add_argument("--max-iter", type=int, default=30, help="at most this many rounds (default 30)")
    t.add_argument("--solver", default="direct",
                   help="direct: Clarabel on the problem data, no cvxpy (default; SDPA, 3x faster on VTOL, returned "
                        "an inaccurate multiplier that stalled the iteration); or a cvxpy solver name (SDPA, CLARABEL)")
    t.add_argument("--no-certificate", action="store_true",
                   help="skip the project's certificate of the final controller (whole box, grid, spectra, frozen peak)")
    flags.add_functional_arguments(t)  # of both steps' lifted LMI and of the final certificate
    t.add_argument("--figure", default=None, help="also write the gamma-per-round curve (PNG)")
    t.add_argument("--quiet", action="store_true", help="no per-round progress on stderr")
    t.set_defaults(func=_cmd_tighten)

    f = sub.add_parser("vk-figure", help="gamma per V-K round of tightened controllers (one PNG)")
    f.add_argument("controllers", nargs="+", help="tightened controller files (JSON)")
    f.add_argument("--out", required=True, help="figure to write (PNG)")
    f.set_defaults(func=_cmd_vk_figure)
