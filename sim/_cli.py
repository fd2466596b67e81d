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
    """Check an output location before any work: the suffix, not a folder, and no ancestor that
    is a file (the folder itself is created when the file is written). ValueError otherwise."""
    p = Path(path)
    if p.suffix.lower() != suffix:
        raise ValueError(f"{flag}: expected a {suffix} file name, got {str(path)!r}")
    if p.is_dir():
        raise ValueError(f"{flag}: expected a file name, got the folder {str(path)!r}")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValueError(f"{flag}: {str(parent)!r} is a file, expected a folder to write {p.name} into")
            break
    from lpvctrl.atomic import check_output_path

    check_output_path(p, flag, (suffix,))  # and writable (a probe file, so it holds for root and /proc too)
    return p


#: exceptions (by class name, so that nothing heavy is imported here) that are one line and exit 2
_EXIT_2 = {"ValueError", "OSError", "SolverFailed", "DivergenceError", "MemoryError"}


def entry_point(prog: str):
    """Decorate a ``main(argv)`` the way ``lpvctrl`` runs its commands: bad input (ValueError),
    an unwritable output (OSError), a solver failure or a diverging run is one line on stderr and
    exit code 2; a failed certificate (CertificationError) exit code 1; Ctrl-C exit code 130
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
                return fn(argv)
            except KeyboardInterrupt:
                print(f"\n{prog}: interrupted (Ctrl-C); stopped, no output written", file=sys.stderr)
                return 130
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
