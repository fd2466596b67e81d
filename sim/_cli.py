"""Small helpers shared by the ``python -m sim.*`` entry points (bad input, Ctrl-C)."""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path


def require_gl(prog: str) -> None:
    """Load MuJoCo now, under the MUJOCO_GL the entry point chose, and turn a backend that is
    unknown or not available here into one line and exit code 2 (instead of a traceback from
    MuJoCo or PyOpenGL). Called first thing by each ``python -m sim.*`` entry point."""
    try:
        import mujoco  # noqa: F401
    except (RuntimeError, ImportError, AttributeError, OSError) as exc:
        gl = os.environ.get("MUJOCO_GL", "<unset>")
        why = (str(exc).splitlines() or [type(exc).__name__])[0][:160]
        print(f"{prog}: error: MUJOCO_GL={gl}: MuJoCo's OpenGL backend is not available on this machine "
              f"({type(exc).__name__}: {why}); use MUJOCO_GL=egl (off-screen, GPU or Mesa EGL), MUJOCO_GL=osmesa "
              f"(software, needs libOSMesa) or MUJOCO_GL=glfw (a display)", file=sys.stderr)
        raise SystemExit(2) from None


def check_output(path, suffix: str, flag: str = "--out") -> Path:
    """One output location checked before any work (a ``suffix`` file, writable): the entry
    points check all of theirs at once with ``lpvctrl.app.flags.check_outputs``; this is the same
    check (``lpvctrl.atomic.check_output_path``) for one path. ValueError naming ``flag``."""
    from lpvctrl.atomic import check_output_path

    return check_output_path(path, flag, (suffix,))


#: exceptions (by class name, so that nothing heavy is imported here) that are one line and exit 2
#: (FloatingPointError: the physics closed loop's "closed loop diverged at t = ..." with gains x50)
_EXIT_2 = {"ValueError", "OSError", "SolverFailed", "DivergenceError", "MemoryError", "FloatingPointError"}

#: the most agents and simulated seconds a physics run may ask for (one MuJoCo scene with a body
#: per agent, compiled and stepped in one process: 10000 agents ran 180 s without output)
MAX_PHYSICS_AGENTS = 1024
MAX_PHYSICS_SECONDS = 3600.0


def check_finite_args(args, limits: dict | None = None) -> None:
    """Every float option of ``args`` finite (argparse's type=float takes 'nan', 'inf', '1e308');
    ``limits``: {dest: largest magnitude} for options whose absurd-but-finite values break the
    physics (a 1e308 N push). ValueError naming the option."""
    import math

    limits = limits or {}
    for name, v in vars(args).items():
        if isinstance(v, float) and (not math.isfinite(v) or abs(v) > limits.get(name, math.inf)):
            flag = "--" + name.replace("_", "-")
            if not math.isfinite(v):
                raise ValueError(f"{flag}: expected a finite number, got {v}")
            raise ValueError(f"{flag}: expected a magnitude of at most {limits[name]:g}, got {v:g}")


def check_physics_run(n_agents, seconds, control_dt: float = 0.01) -> None:
    """Bounds on a physics run's size, checked before the scene is built or the physics runs:
    2 to :data:`MAX_PHYSICS_AGENTS` agents, a positive finite duration of at most
    :data:`MAX_PHYSICS_SECONDS`, and the recorded arrays (about 64 float64 per agent per control
    period) within $LPVCTRL_MAX_MEMORY_GB. ValueError naming --agents / --seconds."""
    import math

    if n_agents is not None and not 2 <= int(n_agents) <= MAX_PHYSICS_AGENTS:
        raise ValueError(f"--agents: expected 2 to {MAX_PHYSICS_AGENTS} agents for a physics run, got {n_agents}")
    if seconds is not None:
        if not (math.isfinite(seconds) and 0 < seconds <= MAX_PHYSICS_SECONDS):
            raise ValueError(f"--seconds: expected a duration in (0, {MAX_PHYSICS_SECONDS:g}] s, got {seconds:g}")
        from lpvctrl.lmi.size import memory_limit_bytes

        est = 8.0 * 64 * (n_agents or 5) * seconds / control_dt
        if est > memory_limit_bytes():
            raise ValueError(f"--seconds/--agents: {seconds:g} s of {n_agents} agents would record about "
                             f"{est / 1e9:.3g} GB, above the limit of {memory_limit_bytes() / 1e9:.3g} GB; "
                             "shorten --seconds or use fewer --agents (or raise LPVCTRL_MAX_MEMORY_GB)")


def entry_point(prog: str):
    """Decorate a ``main(argv)`` the way ``lpvctrl`` runs its commands: bad input (ValueError),
    an unwritable output (OSError), a solver failure or a diverging run is one line on stderr and
    exit code 2; a failed certificate (CertificationError) exit code 1; Ctrl-C exit code 130,
    SIGTERM 143 and SIGHUP 129 (the same clean stop)
    with one line, at once even inside a native solve (lpvctrl.atomic.EXIT_ON_INTERRUPT)."""
    def deco(fn):
        @functools.wraps(fn)
        def main(argv=None) -> int:
            import lpvctrl.atomic
            from lpvctrl.lmi import witness

            folder_before = witness.use_folder(witness.cache_root() / "witness")  # solved once, re-checked after
            before = lpvctrl.atomic.EXIT_ON_INTERRUPT
            lpvctrl.atomic.EXIT_ON_INTERRUPT = True
            try:
                with lpvctrl.atomic.sigterm_as_interrupt():  # SIGTERM: the same clean stop, exit 143
                    return fn(argv)
            except KeyboardInterrupt as exc:
                print(f"\n{prog}: {lpvctrl.atomic.stop_words(exc)}; stopped, no output written", file=sys.stderr)
                return lpvctrl.atomic.stop_exit_code(exc)
            except Exception as exc:  # noqa: BLE001 - sorted by kind below, anything else re-raised
                names = {c.__name__ for c in type(exc).__mro__}
                if "CertificationError" in names:
                    print(f"{prog}: {exc}", file=sys.stderr)
                    return 1
                if names & _EXIT_2:
                    msg = str(exc) or type(exc).__name__
                    print(f"{prog}: error: {msg}", file=sys.stderr)
                    return 2
                raise
            finally:
                lpvctrl.atomic.EXIT_ON_INTERRUPT = before
                witness.use_folder(folder_before)
        return main
    return deco
