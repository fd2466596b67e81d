"""One place that calls cvxpy solvers, captures their progress and judges their status."""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import re
import signal
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # cvxpy is imported where a problem is solved: the CLI's commands that solve none
    import cvxpy as cp  # (simulate, falsify, campaign) and its Ctrl-C set-up do not pay its import

__all__ = ["SolveReport", "SolverFailed", "Infeasible", "Inaccurate", "solve", "available_solvers", "check_solver", "DEFAULT_SOLVER",
           "CERTIFY_SOLVER", "SOLVER_LIMITS", "exit_on_interrupt", "judge", "run_in_child"]

#: the default solvers (chosen by bench/bench_synthesis.py) live in a light module for the CLI parsers
from lpvctrl.lmi.defaults import CERTIFY_SOLVER, DEFAULT_SOLVER  # noqa: E402  (re-exported)

# cvxpy's status strings (cvxpy.settings; tests/test_solvers.py checks them against cvxpy's constants)
_ACCEPTED = {"optimal": False, "optimal_inaccurate": True}  # status -> inaccurate flag
_INFEASIBLE = {"infeasible", "infeasible_inaccurate", "unbounded", "unbounded_inaccurate"}
_USER_LIMIT = "user_limit"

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


class Inaccurate(SolverFailed):
    """The solver stopped at its iteration or time limit, or reports an inaccurate result that is
    not acceptable (e.g. "infeasible_inaccurate"): neither a solution nor a proof of infeasibility."""


#: Iteration and time limits passed to each solver unless the caller gives its own, so that a
#: failing solve ends in seconds, not minutes (SCS's default is 100000 iterations with no time
#: limit: an infeasible plant ran 10 minutes). The time limit is per solve, in seconds, and can be
#: raised with $LPVCTRL_SOLVER_TIME_LIMIT.
SOLVER_LIMITS = {
    "SCS": {"max_iters": 10000},
    "CLARABEL": {"max_iter": 200},
    "SDPA": {"maxIteration": 100},
    "CVXOPT": {"max_iters": 200},
}
_TIME_LIMIT_OPTION = {"SCS": "time_limit_secs", "CLARABEL": "time_limit"}
DEFAULT_TIME_LIMIT = 300.0


def _time_limit() -> float:
    from lpvctrl.lmi.size import positive_env

    return positive_env("LPVCTRL_SOLVER_TIME_LIMIT", DEFAULT_TIME_LIMIT, "seconds")


# -- Ctrl-C ----------------------------------------------------------------------------------
# SIGINT during a solve used to be raised inside _FdCapture.write, which Clarabel's native code
# calls and whose exceptions it drops: the interrupt was lost and the command went on. During a
# solve SIGINT is now caught by our own handler and never raised into native code. In a command
# line tool (exit_on_interrupt(True), set by the entry points) a watcher thread woken by the
# signal's wakeup fd prints one line and ends the process with status 130 at once, whatever the
# solver is doing; outputs are written atomically after the solve, so none is touched. In a
# library caller (the default) the interrupt is held until the solver returns and then raised
# as KeyboardInterrupt, so it is never lost.
def exit_on_interrupt(enabled: bool = True) -> None:
    """Make Ctrl-C during a solve end the process at once with status 130 and one line on
    stderr (for command line entry points; a library caller gets KeyboardInterrupt after the
    solver returns instead). The flag is ``lpvctrl.atomic.EXIT_ON_INTERRUPT``."""
    import lpvctrl.atomic

    lpvctrl.atomic.EXIT_ON_INTERRUPT = bool(enabled)


def _exit_mode() -> bool:
    import lpvctrl.atomic

    return lpvctrl.atomic.EXIT_ON_INTERRUPT


_EXITING = threading.Lock()
#: solvers whose native code holds the GIL for the whole solve and never calls back into Python:
#: no Python signal handler can run until they return, so in a command line tool they run in a
#: forked child that the parent (waiting in Python) kills on Ctrl-C
_HOLDS_GIL = {"SDPA"}
_CHILDREN: set[int] = set()


def run_in_child(job):
    """``job()`` in a forked child (for native solvers that hold the GIL, see above); its return
    value (picklable) comes back through a pipe. An exception of ``job`` is raised here (the same
    exception when it pickles, else a RuntimeError with its text); a child that ends without an
    answer is a SolverFailed ("crashed"). The parent waits in Python, so Ctrl-C and SIGTERM are
    handled at once, and the child never outlives it."""
    import pickle

    r, w = os.pipe()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # child: run, send the answer, leave without running any parent cleanup
        code = 0
        try:
            os.close(r)
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides
            for sig in (signal.SIGTERM, signal.SIGHUP):  # a signal of its own (or the parent's kill) ends it
                if signal.getsignal(sig) is not signal.SIG_IGN:  # (SIGHUP stays ignored under nohup)
                    signal.signal(sig, signal.SIG_DFL)
            try:
                payload = {"value": job()}
            except Exception as exc:  # noqa: BLE001 - raised again in the parent
                try:
                    pickle.dumps(exc)
                    payload = {"error": exc}
                except Exception:  # noqa: BLE001
                    payload = {"error": RuntimeError(f"{type(exc).__name__}: {exc}")}
            data = pickle.dumps(payload)
            with os.fdopen(w, "wb") as f:
                f.write(data)
        except BaseException:  # noqa: BLE001 - anything else: the parent reports it
            code = 1
        finally:
            sys.stdout.flush()
            os._exit(code)
    os.close(w)
    _CHILDREN.add(pid)
    status = None
    try:
        chunks = []
        while True:
            chunk = os.read(r, 1 << 20)  # Python-level wait: Ctrl-C / SIGTERM is handled here at once
            if not chunk:
                break
            chunks.append(chunk)
        _, status = os.waitpid(pid, 0)
    finally:
        if status is None:  # left by an exception (an interrupt, SIGTERM): the child must not outlive us
            try:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
            except OSError:
                pass
        _CHILDREN.discard(pid)
        os.close(r)
    if not chunks or os.waitstatus_to_exitcode(status) != 0:
        raise SolverFailed(f"the solve process ended without a result "
                           f"(exit status {os.waitstatus_to_exitcode(status)})", status="crashed")
    payload = pickle.loads(b"".join(chunks))
    if "error" in payload:
        raise payload["error"]
    return payload["value"]


def _solve_in_child(problem: cp.Problem, solver: str, opts: dict) -> None:
    """problem.solve in a forked child (:func:`run_in_child`); the status, value, statistics and
    variable values are set on ``problem`` as cvxpy's own unpacking does. A cvxpy SolverError in
    the child is raised here."""
    def job():
        problem.solve(solver=solver, verbose=True, **opts)
        return {"status": problem.status, "value": problem._value, "stats": problem.solver_stats,
                "compile": problem.compilation_time, "vars": [v.value for v in problem.variables()]}

    try:
        payload = run_in_child(job)
    except SolverFailed as exc:
        if exc.status == "crashed":
            raise SolverFailed(f"solver {solver}: {exc}", status="crashed") from None
        raise
    for v, val in zip(problem.variables(), payload["vars"]):
        v.value = val
    problem._status = payload["status"]
    problem._value = payload["value"]
    problem._solver_stats = payload["stats"]
    problem._compilation_time = payload["compile"]


def _hard_exit(label: str, solver: str, signum: int = signal.SIGINT) -> None:
    code = 128 + int(signum)  # 130 for Ctrl-C, 143 for SIGTERM
    if not _EXITING.acquire(blocking=False):  # the watcher and the handler may both get here
        time.sleep(60)
        os._exit(code)
    from lpvctrl.atomic import discard_pending_outputs

    for pid in list(_CHILDREN):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    discard_pending_outputs()
    try:
        from lpvctrl.atomic import signal_words

        os.write(2, f"\n{signal_words(signum)} during the {solver} solve '{label}'; stopped, no output written\n".encode())
    finally:
        os._exit(code)


@contextlib.contextmanager
def _interruptible(label: str, solver: str):
    """Hold SIGINT out of the solver's native code for the duration of a solve (see above)."""
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield None  # not ours to manage (a worker thread, or the caller installed its own handler)
        return
    from lpvctrl.atomic import STOP_SIGNALS, Terminated, sigterm_handled

    term = [s for s in STOP_SIGNALS if sigterm_handled(s)]  # an entry point's clean stops: held out too
    hit = []

    def handler(signum, frame):  # runs in the main thread, possibly inside a native callback
        hit.append(signum)
        if _exit_mode():
            _hard_exit(label, solver, signum)

    r = w = None
    old_wakeup = None
    if _exit_mode():
        r, w = os.pipe()
        os.set_blocking(w, False)

        def watch() -> None:
            try:
                data = os.read(r, 64)
            except OSError:
                return
            if data and signal.SIGINT in data:
                _hard_exit(label, solver)
            for sig in term:
                if data and sig in data:
                    _hard_exit(label, solver, sig)

        old_wakeup = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        threading.Thread(target=watch, daemon=True, name="lpvctrl-sigint-watch").start()
    signal.signal(signal.SIGINT, handler)
    before_term = {sig: signal.signal(sig, handler) for sig in term}
    try:
        yield hit
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        for sig, old in before_term.items():
            signal.signal(sig, old)
        if w is not None:
            signal.set_wakeup_fd(old_wakeup if old_wakeup is not None else -1)
            os.close(w)  # the watcher's read returns b"" and it ends
            os.close(r)
    if hit:
        stop = next((sig for sig in hit if sig != signal.SIGINT), None)
        raise Terminated(stop) if stop is not None else KeyboardInterrupt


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
    """The installed SDP solvers (asked once per process: cvxpy probes every solver it knows by
    importing it, about 25 ms a call, and a bisection asks before every solve)."""
    return list(_installed_sdp_solvers())


#: the SDP solvers cvxpy can call and the Python module each one needs
SDP_SOLVER_MODULES = {"CLARABEL": "clarabel", "SCS": "scs", "SDPA": "sdpap", "CVXOPT": "cvxopt", "MOSEK": "mosek"}


@functools.lru_cache(maxsize=1)
def _installed_sdp_solvers() -> tuple[str, ...]:
    """The SDP solvers whose module is installed, found without importing them or cvxpy (whose
    own ``installed_solvers`` imports cvxpy, about 1 s, and every solver it knows;
    tests/test_solvers.py checks that both lists agree)."""
    import importlib.util

    return tuple(name for name, mod in SDP_SOLVER_MODULES.items() if importlib.util.find_spec(mod) is not None)


def check_solver(solver) -> str:
    """The upper-cased name of an installed SDP solver, or ValueError naming the choices (used by
    the entry points before any work starts)."""
    name = str(solver).upper()
    if name not in available_solvers():
        raise ValueError(f"solver: expected one of the installed SDP solvers {available_solvers()}, got {solver!r}")
    return name


_WORDS = re.compile(r"(status|infeasib|unbounded|singular|max(imum)? ?iter|time ?limit|stalled|"
                    r"insufficient|numerical|error|failed|pdINF|pFEAS|dFEAS|noINFO|UNBOUNDED)", re.I)


def _solver_words(lines: list[str]) -> str:
    """The solver's own last words about why it stopped (its status lines), for error messages."""
    said = [ln.strip() for ln in lines
            if ln.strip() and _WORDS.search(ln) and not ln.lstrip().startswith(("-", "=", "(CVXPY)"))
            and ln.strip() not in ("Numerical solver", "Summary")]
    return "; ".join(dict.fromkeys(said[-3:]))[:300]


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
        if self.progress and self.history and exc[0] is None:  # a terminal saw the live line; a log gets one
            it, obj = self.history[-1]
            print("" if self._tty else f"  {self.label}: {it} iterations, objective {obj:.6e}", file=sys.stderr)
        return False


def judge(label: str, solver: str, status: str, iters: int | None, opts: dict, lines: list[str], wall: float) -> None:
    """Raise what a solve's ``status`` (cvxpy's words) means unless it is a solution: Infeasible
    (infeasible or unbounded), Inaccurate (a limit, an inaccurate non-solution, or an accepted
    "inaccurate" answer at the iteration limit: where the solver gave up), SolverFailed (anything
    else); the solver's own last words from its log ``lines`` in the message."""
    words = _solver_words(lines)
    said = f" (solver says: {words})" if words else ""
    if status in _INFEASIBLE:
        raise Infeasible(f"{label}: solver {solver} reports the LMIs {status}{said}", status=status)
    if status not in _ACCEPTED:
        if status == _USER_LIMIT or "inaccurate" in str(status):
            raise Inaccurate(f"{label}: solver {solver} stopped without a solution: status {status!r}{said} "
                             f"after {wall:.1f} s (limits {opts})", status=status)
        raise SolverFailed(f"{label}: solver {solver} failed with status {status!r}{said}", status=status)
    cap_iters = next((v for k, v in opts.items() if k in ("max_iters", "max_iter", "maxIteration")), None)
    if _ACCEPTED[status] and iters is not None and cap_iters is not None and iters >= cap_iters:
        # an "inaccurate" answer at the iteration limit is where the solver gave up, not a solution
        raise Inaccurate(f"{label}: solver {solver} stopped at its iteration limit ({iters} iterations, status "
                         f"{status!r}{said}) after {wall:.1f} s: neither a solution nor a proof of infeasibility",
                         status=status)


def solve(problem: cp.Problem, solver: str = DEFAULT_SOLVER, *, progress: bool = False,
          label: str = "solve", **opts) -> SolveReport:
    """Solve ``problem`` with ``solver``; return a SolveReport or raise Infeasible / SolverFailed.

    Accepts "optimal" and, flagged as inaccurate, "optimal_inaccurate"; the caller re-checks the
    LMIs numerically in either case. A SolverError (Clarabel raises one near the feasibility
    boundary) counts as infeasible.
    """
    import cvxpy as cp

    solver = check_solver(solver)
    limits = dict(SOLVER_LIMITS.get(solver, {}))
    if solver in _TIME_LIMIT_OPTION:
        limits[_TIME_LIMIT_OPTION[solver]] = _time_limit()
    opts = {**limits, **opts}
    t0 = time.perf_counter()
    cap = _FdCapture(_ITER_PATTERNS.get(solver), progress, label)
    logger = logging.getLogger("__cvxpy__")
    level = logger.level
    logger.setLevel(logging.WARNING)  # keep the solver's own log (parsed for progress), not cvxpy's
    try:
        with _interruptible(label, solver), cap, warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            if solver in _HOLDS_GIL and _exit_mode() and hasattr(os, "fork") \
                    and threading.current_thread() is threading.main_thread():
                _solve_in_child(problem, solver, opts)
            else:
                problem.solve(solver=solver, verbose=True, **opts)
    except cp.error.SolverError as exc:
        if any("interrupted" in ln.lower() for ln in cap.lines[-5:]):
            # SCS installs its own SIGINT handler during a solve and returns "interrupted"
            if _exit_mode():
                _hard_exit(label, solver)
            raise KeyboardInterrupt from exc
        words = _solver_words(cap.lines)
        raise Infeasible(f"{label}: solver {solver} failed ({exc}{'; ' + words if words else ''}); treated as infeasible",
                         status="solver_error") from exc
    finally:
        logger.setLevel(level)
    wall = time.perf_counter() - t0
    status = problem.status
    stats = problem.solver_stats
    judge(label, solver, status, getattr(stats, "num_iters", None), opts, cap.lines, wall)
    compile_time = float(getattr(problem, "compilation_time", 0.0) or 0.0)
    return SolveReport(
        solver=solver, status=status, inaccurate=_ACCEPTED[status],
        solve_time=float(stats.solve_time) if stats and stats.solve_time else wall - compile_time,
        compile_time=compile_time, objective=float(problem.value), history=cap.history,
        warnings=[str(w.message) for w in caught],
    )
