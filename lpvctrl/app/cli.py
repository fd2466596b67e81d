"""The ``lpvctrl`` command line: argparse wiring of library calls, no logic of its own.

Each command family lives in its own module with an ``add_parsers(subparsers)`` function;
:data:`COMMAND_MODULES` lists them (adding a command is one module and one line here). Every
subcommand sets ``func``, a function of the parsed namespace that returns the exit code.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main", "build_parser", "COMMAND_MODULES"]

#: modules that register subcommands, in the order they appear in ``lpvctrl --help``
COMMAND_MODULES = (
    "lpvctrl.app.cli_core",       # synth, certify, examples, delay-margin
    "lpvctrl.app.cli_simulate",   # simulate, figures
    "lpvctrl.app.cli_tight",      # tighten, vk-figure
    "lpvctrl.app.cli_campaign",   # campaign, campaign-report, campaign-replay, falsify
)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lpvctrl",
        description="Certified distributed LPV output-feedback control with delay and switching topology "
                    "(Zakwan & Ahmed 2020, corrected).",
    )
    sub = p.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one command; exit codes: 0 done, 1 a certificate failed (or nothing is certified),
    2 bad input or a solver failure (one line on stderr, no traceback), 130 Ctrl-C, 143 SIGTERM,
    129 SIGHUP (the same clean stop as Ctrl-C: solver child processes ended, temp files removed).

    Parsing imports no solver: ``--help`` and usage errors answer without loading cvxpy."""
    from lpvctrl.atomic import sigterm_as_interrupt, stop_exit_code, stop_words

    try:
        with sigterm_as_interrupt():
            return _run(argv)
    except KeyboardInterrupt as exc:  # also Terminated (SIGTERM), before the command started or after it
        print(f"\nlpvctrl: {stop_words(exc)}; stopped, no output written", file=sys.stderr)
        return stop_exit_code(exc)


def _check_finite(args: argparse.Namespace) -> None:
    """Every float option finite (argparse's type=float takes 'nan' and 'inf')."""
    import math

    for name, v in vars(args).items():
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"--{name.replace('_', '-')}: expected a finite number, got {v}")


def _run(argv) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        _check_finite(args)
        from lpvctrl.lmi import witness
        from lpvctrl.lmi.solvers import exit_on_interrupt

        folder_before = witness.use_folder(witness.cache_root() / "witness")  # solved once, re-checked after
        exit_on_interrupt(True)  # Ctrl-C (SIGTERM) inside a native solve: one line, status 130 (143), at once
        try:
            return int(args.func(args) or 0)
        finally:
            exit_on_interrupt(False)
            witness.use_folder(folder_before)
    except KeyboardInterrupt as exc:
        from lpvctrl.atomic import stop_exit_code, stop_words

        print(f"\nlpvctrl: {stop_words(exc)}; stopped, no output written", file=sys.stderr)
        return stop_exit_code(exc)
    except (ValueError, OSError, RuntimeError) as exc:
        from lpvctrl.lmi.solvers import SolverFailed
        from lpvctrl.synth.pipeline import CertificationError

        if isinstance(exc, CertificationError):
            print(f"lpvctrl: {exc}", file=sys.stderr)
            return 1
        if isinstance(exc, (ValueError, SolverFailed, OSError)):
            print(f"lpvctrl: error: {exc}", file=sys.stderr)
            return 2
        raise
    except MemoryError:
        print("lpvctrl: error: out of memory; lower the problem size (see the size limits in --help)",
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
