"""Atomic output files: write to a temp file beside the target, move it into place on success.

Every writer of the project (controllers, runs, recordings, reports, figures, videos) goes
through :func:`atomic_output`, so an error or an interrupt never leaves a half-written file.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["atomic_output", "write_json_atomic", "save_figure", "check_output_path", "discard_pending_outputs",
           "Terminated", "sigterm_as_interrupt", "sigterm_handled", "stop_exit_code", "stop_words", "signal_words",
           "STOP_SIGNALS"]

#: set by command line entry points (lpvctrl, python -m sim.*): Ctrl-C during a native solve ends
#: the process at once with status 130 (see lpvctrl.lmi.solvers); a plain flag here so that
#: entry points can set it without importing the solvers (and cvxpy)
EXIT_ON_INTERRUPT = False

#: temp files of atomic_output blocks in progress (removed by discard_pending_outputs on a hard exit)
_PENDING: set[Path] = set()


#: the signals that stop a command cleanly, as Ctrl-C does: SIGTERM (``timeout``, a CI cancel,
#: ``docker stop``, batch schedulers) and SIGHUP (the terminal closed)
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP (``signum``), raised where Ctrl-C's KeyboardInterrupt would be, so that it
    takes the same clean path: solver child processes ended, temp files removed, nothing
    half-written; entry points exit 128 + signum for it (143 for SIGTERM)."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__()
        self.signum = int(signum)


def _on_sigterm(signum, frame):
    raise Terminated(signum)


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM and SIGHUP into :class:`Terminated` (a KeyboardInterrupt) while the block
    runs, in the main thread only, and only where the signal has its default disposition (a
    caller's own handler, or SIGHUP ignored under ``nohup``, is left alone). The command line
    entry points (``lpvctrl``, ``python -m sim.*``) run their command inside it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {}
    for sig in STOP_SIGNALS:
        if signal.getsignal(sig) in (signal.SIG_DFL, _on_sigterm):
            before[sig] = signal.signal(sig, _on_sigterm)
    try:
        yield
    finally:
        for sig, old in before.items():
            signal.signal(sig, old)


def sigterm_handled(sig: int = signal.SIGTERM) -> bool:
    """Whether ``sig`` is turned into :class:`Terminated` now (see :func:`sigterm_as_interrupt`)."""
    return signal.getsignal(sig) is _on_sigterm


def stop_exit_code(exc: BaseException) -> int:
    """The exit status of a clean stop: 128 + the signal for :class:`Terminated` (143 for SIGTERM,
    129 for SIGHUP), 130 for Ctrl-C."""
    return 128 + exc.signum if isinstance(exc, Terminated) else 130


def stop_words(exc: BaseException) -> str:
    """How a stop is named in the one line an entry point prints."""
    return signal_words(exc.signum) if isinstance(exc, Terminated) else "interrupted (Ctrl-C)"


def signal_words(signum: int) -> str:
    if signum == signal.SIGINT:
        return "interrupted (Ctrl-C)"
    return f"{'hung up' if signum == signal.SIGHUP else 'terminated'} ({signal.Signals(signum).name})"


def discard_pending_outputs() -> None:
    """Remove the temp files of every atomic_output in progress (for an exit that skips ``finally``
    blocks, such as Ctrl-C during a native solve); the targets themselves are never touched."""
    for tmp in list(_PENDING):
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass


def check_output_path(path: str | Path, option: str, suffixes: tuple[str, ...] | None = None,
                      *, directory: bool = False) -> Path:
    """Check, before any work, that ``path`` can be written; raise ValueError naming ``option``.

    A file output (``directory=False``): a known suffix (one of ``suffixes``), not an existing
    directory, its parent an existing writable directory or creatable (the nearest existing
    ancestor is a writable directory). A directory output: not an existing file, and the directory
    (or its nearest existing ancestor) writable. Writability is tested with a probe file that is
    removed at once; nothing else is created.
    """
    p = Path(path)
    text = str(path)
    if not text.strip():
        raise ValueError(f"{option}: expected a file name, got an empty string")
    if "\0" in text:
        raise ValueError(f"{option}: expected a file name without a NUL character, got {text[:60]!r}")
    _check_name_lengths(p, option, text, 0 if directory else _TMP_EXTRA)
    if directory:
        if p.exists() and not p.is_dir():
            raise ValueError(f"{option}: expected a directory, got the existing file {text!r}")
        _writable_dir(p if p.exists() else p.parent, option, text)
        return p
    if os.path.lexists(p) and not p.exists():
        try:
            os.stat(p)
        except OSError as exc:
            if exc.errno == errno.ELOOP:  # writing through it fails only at the end, after the work
                raise ValueError(f"{option}: {text!r} is a symbolic link loop; expected a file name") from None
    if suffixes is not None and p.suffix.lower() not in suffixes:
        want = " or ".join(suffixes)
        raise ValueError(f"{option}: expected a {want} file name, got {text!r}")
    if p.is_dir():
        raise ValueError(f"{option}: {text!r} is a directory; expected a file name")
    if p.exists() and not os.access(p, os.W_OK):
        raise ValueError(f"{option}: {text!r} exists and is not writable")
    _writable_dir(p.parent, option, text)
    return p


#: characters a temp file of atomic_output adds to its target's name (".", ".", 8 random, ".tmp")
_TMP_EXTRA = 14


def _check_name_lengths(p: Path, option: str, text: str, extra: int) -> None:
    """Every component within the file system's name limit (the last one with room for the temp
    file's marks) and the whole path within its path limit: a 300-character name failed only
    when the output was written, after the work."""
    try:
        name_max = os.pathconf(_nearest_existing(p), "PC_NAME_MAX")
        path_max = os.pathconf(_nearest_existing(p), "PC_PATH_MAX")
    except (OSError, ValueError):
        name_max, path_max = 255, 4096
    parts = p.parts
    for i, part in enumerate(parts):
        room = name_max - (extra if i == len(parts) - 1 else 0)
        if len(os.fsencode(part)) > room:
            raise ValueError(f"{option}: the name {part[:40]!r}... is {len(os.fsencode(part))} bytes long; expected at "
                             f"most {room} (the file system allows {name_max} per name)")
    if len(os.fsencode(os.path.abspath(p))) + extra > path_max:
        raise ValueError(f"{option}: the path is {len(os.fsencode(os.path.abspath(p)))} bytes long; expected at most "
                         f"{path_max - extra}")


def _nearest_existing(p: Path) -> Path:
    probe = Path(os.path.abspath(p))
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    return probe if probe.is_dir() else probe.parent


def _writable_dir(d: Path, option: str, text: str) -> None:
    d = Path(d) if str(d) else Path(".")
    probe = d
    while not probe.exists():
        if os.path.lexists(probe):  # a link that cannot be followed: a loop, or a missing target
            raise ValueError(f"{option}: cannot write {text!r}: {str(probe)!r} is a symbolic link that cannot be "
                             f"followed (a loop or a missing target)")
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{option}: cannot create {text!r}: {str(probe)!r} is a file, not a directory")
    where = "its folder" if probe == d else "the nearest existing folder"
    try:  # os.access is not enough (root, read-only mounts, /proc): try a probe file
        fd, tmp = tempfile.mkstemp(dir=probe, prefix=".lpvctrl-probe-")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise ValueError(f"{option}: cannot write {text!r}: {where} {str(probe)!r} is not writable "
                         f"({exc.strerror or exc})") from None


@contextmanager
def atomic_output(path: str | Path, mode: int = 0o644) -> Iterator[Path]:
    """Yield a temp path beside ``path`` (same suffix, so writers that pick a format by suffix
    work); on a clean exit it replaces ``path``, on any exception it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    tmp_path = Path(tmp)
    _PENDING.add(tmp_path)
    try:
        yield tmp_path
        os.chmod(tmp_path, mode)
        os.replace(tmp_path, path)
    finally:
        _PENDING.discard(tmp_path)
        tmp_path.unlink(missing_ok=True)


def write_json_atomic(obj, path: str | Path, indent: int = 1) -> Path:
    """json.dump ``obj`` to ``path`` atomically."""
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=indent))
    return Path(path)


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Save a matplotlib figure atomically, then close it if pyplot manages it (also on error)."""
    import sys

    try:
        with atomic_output(path) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        if "matplotlib.pyplot" in sys.modules:
            sys.modules["matplotlib.pyplot"].close(fig)
    return Path(path)
