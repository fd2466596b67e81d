"""One place that calls cvxpy solvers, captures their progress and judges their status."""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field

import cvxpy as cp

__all__ = ["SolveReport", "SolverFailed", "Infeasible", "solve", "available_solvers", "DEFAULT_SOLVER", "CERTIFY_SOLVER"]

#: Synthesis default, chosen by bench/bench_synthesis.py (time and certificate on both examples):
#: SDPA works on the Schur complement in the decision variables and was 7-8x faster than
#: Clarabel on the VTOL synthesis; see README "Solvers".
DEFAULT_SOLVER = "SDPA"
#: Certificate default: a different algorithm from the synthesis default, and one that reports
#: "optimal" (not "optimal_inaccurate") on the analysis LMIs of both examples.
CERTIFY_SOLVER = "CLARABEL"

_ACCEPTED = {cp.OPTIMAL: False, cp.OPTIMAL_INACCURATE: True}  # status -> inaccurate flag
_INFEASIBLE = {cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE, cp.UNBOUNDED, cp.UNBOUNDED_INACCURATE}

# one iteration line of each solver's log: iteration number, then the primal objective
_ITER_PATTERNS = {
    "CLARABEL": re.compile(r"^\s*(\d+)\s+([-+]?\d\.\d+e[-+]\d+)\s+([-+]?\d\.\d+e[-+]\d+)"),
    "SCS": re.compile(r"^\s*(\d+)\|\s*[\d.e+-]+\s+[\d.e+-]+\s+[\d.e+-]+\s+([-+]?[\d.]+e[-+]\d+)"),
    "SDPA": re.compile(r"^\s*(\d+)\s+[\d.e+-]+\s+[\d.e+-]+\s+[\d.e+-]+\s+([-+]?[\d.]+e[-+]\d+)"),
    "CVXOPT": re.compile(r"^\s*(\d+):\s+([-+]?\d\.\d+e[-+]\d+)"),
}


class SolverFailed(RuntimeError):
    """The solver stopped without an acceptable solution (status or exception in the message)."""

    def __init__(self, message: str, status: str | None = None):
        super().__init__(message)
        self.status = status


class Infeasible(SolverFailed):
    """The solver reports the LMIs infeasible (or broke down at the feasibility boundary)."""


@dataclass
class SolveReport:
    """What one solve did: solver name, status, wall time (s), iterations and the objective per iteration."""

    solver: str
    status: str
    inaccurate: bool
    solve_time: float
    compile_time: float
    objective: float
    history: list[tuple[int, float]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def available_solvers() -> list[str]:
    return [s for s in cp.installed_solvers() if s in ("CLARABEL", "SCS", "SDPA", "CVXOPT", "MOSEK")]


class _FdCapture:
    """Capture fd 1 (the solvers print from native code) while echoing parsed progress to stderr."""

    def __init__(self, pattern: re.Pattern | None, progress: bool, label: str):
        self.pattern, self.progress, self.label = pattern, progress, label
        self.lines: list[str] = []
        self.history: list[tuple[int, float]] = []

    def write(self, text: str) -> int:  # solvers that print through Python's sys.stdout
        self._partial += text
        *lines, self._partial = self._partial.split("\n")
        for line in lines:
            self._line(line + "\n")
        return len(text)

    def flush(self) -> None:
        pass

    def _line(self, line: str) -> None:
        self.lines.append(line)
        m = self.pattern.match(line) if self.pattern else None
        if m:
            it, obj = int(m.group(1)), float(m.group(2))
            self.history.append((it, obj))
            if self.progress and self._tty:
                print(f"\r  {self.label}: iteration {it:3d}  objective {obj: .6e}", end="", file=sys.stderr, flush=True)

    def __enter__(self):
        self._partial = ""
        self._tty = sys.stderr.isatty()
        self._redirect = contextlib.redirect_stdout(self)
        sys.stdout.flush()
        self._saved = os.dup(1)
        r, w = os.pipe()
        os.dup2(w, 1)
        os.close(w)
        self._reader = threading.Thread(target=self._pump, args=(r,), daemon=True)
        self._reader.start()
        self._redirect.__enter__()
        return self

    def _pump(self, fd: int) -> None:
        with os.fdopen(fd, "r", errors="replace") as f:
            for line in f:
                self._line(line)

    def __exit__(self, *exc):
        self._redirect.__exit__(*exc)
        sys.stdout.flush()
        os.dup2(self._saved, 1)
        os.close(self._saved)
        self._reader.join(timeout=5)
        if self.progress and self.history:  # a terminal saw the live line; a log gets one line
            it, obj = self.history[-1]
            print("" if self._tty else f"  {self.label}: {it} iterations, objective {obj:.6e}", file=sys.stderr)
        return False


def solve(problem: cp.Problem, solver: str = DEFAULT_SOLVER, *, progress: bool = False,
          label: str = "solve", **opts) -> SolveReport:
    """Solve ``problem`` with ``solver``; return a SolveReport or raise Infeasible / SolverFailed.

    Accepts "optimal" and, flagged as inaccurate, "optimal_inaccurate"; the caller re-checks the
    LMIs numerically in either case. A SolverError (Clarabel raises one near the feasibility
    boundary) counts as infeasible.
    """
    solver = solver.upper()
    if solver not in cp.installed_solvers():
        raise ValueError(f"solver: {solver!r} is not installed; installed SDP solvers: {available_solvers()}")
    t0 = time.perf_counter()
    cap = _FdCapture(_ITER_PATTERNS.get(solver), progress, label)
    logger = logging.getLogger("__cvxpy__")
    level = logger.level
    logger.setLevel(logging.WARNING)  # keep the solver's own log (parsed for progress), not cvxpy's
    try:
        with cap, warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            problem.solve(solver=solver, verbose=True, **opts)
    except cp.error.SolverError as exc:
        raise Infeasible(f"{label}: solver {solver} failed ({exc}); treated as infeasible", status="solver_error") from exc
    finally:
        logger.setLevel(level)
    wall = time.perf_counter() - t0
    status = problem.status
    if status in _INFEASIBLE:
        raise Infeasible(f"{label}: solver {solver} reports the LMIs {status}", status=status)
    if status not in _ACCEPTED:
        raise SolverFailed(f"{label}: solver {solver} stopped with status {status!r}", status=status)
    stats = problem.solver_stats
    compile_time = float(getattr(problem, "compilation_time", 0.0) or 0.0)
    return SolveReport(
        solver=solver, status=status, inaccurate=_ACCEPTED[status],
        solve_time=float(stats.solve_time) if stats and stats.solve_time else wall - compile_time,
        compile_time=compile_time, objective=float(problem.value), history=cap.history,
        warnings=[str(w.message) for w in caught],
    )
