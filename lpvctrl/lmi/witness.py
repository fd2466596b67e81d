"""Witnesses of solved analysis LMIs, kept so that one problem is solved once.

An analysis LMI is a proof with a witness: the decision vector x at which every imposed LMI is
negative definite. Checking a witness needs no solver (numpy eigenvalues of the LMIs at x, the
checks :func:`lpvctrl.lmi.analysis.analyze` runs on every solution anyway); finding one is the
expensive part. This store keeps the witness of each problem solved, keyed by the sha256 of the
problem's own numbers (every LMI's coefficient matrices, margins, the objective, the solver
names), so that the same problem met again, in this process or in a later run, is answered by
re-checking the stored witness instead of solving. A stored witness is never trusted: it is
re-checked in full, and one that fails (edited, truncated, from another problem) is ignored and
the problem is solved as usual. Since the key is the problem itself, a change in the code that
builds the LMIs changes the key.

Where: always in memory (per process, the last :data:`MEMORY_ENTRIES` problems); on disk only
when a folder is configured: the folder an entry point names with :func:`use_folder` (``lpvctrl``
and ``python -m sim.*`` name the one cache's ``witness/`` folder, ``renders/cache/witness`` or
``$LPVCTRL_CACHE_DIR/witness``; ``python -m sim.demo`` its own ``--out``'s cache), else
``$LPVCTRL_CACHE_DIR/witness`` if that variable is set. ``LPVCTRL_WITNESS=0`` turns the store off (the
benchmarks do, to time the solvers).

Shipped: a problem not found there is looked up in :data:`SHIPPED_FOLDER`
(``lpvctrl/examples/witness``, read only), the witnesses of the paper's certificates (the
published gains' and the paper examples' syntheses', written by ``python -m sim.certified
witnesses``), so that a fresh clone re-checks them (about 1 s for the published VTOL gains)
instead of solving them (about 40 s). They are looked up by the same key and re-checked in full
like any other; a problem whose numbers differ in a bit (other code, another machine's floating
point) has another key and is solved as usual.
"""

from __future__ import annotations

import hashlib
import os
from collections import OrderedDict
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np

__all__ = ["Witness", "ProblemKey", "SHIPPED_FOLDER", "cache_root", "lookup", "store", "mark_failed", "failed", "use_folder", "disabled", "enabled",
           "clear_memory", "MEMORY_ENTRIES", "MAX_WITNESS_ENTRIES"]

#: problems whose witness is kept in memory (each a vector of a few thousand floats at most)
MEMORY_ENTRIES = 256
#: the largest witness read from disk (floats): the size check happens before the file is read
MAX_WITNESS_ENTRIES = 2_000_000

_MEMORY: OrderedDict[str, "Witness"] = OrderedDict()
_FAILED: set[str] = set()
_FOLDER: Path | None = None
_DISABLED = 0
#: the witnesses shipped with the package (read only; see the module docstring)
SHIPPED_FOLDER = Path(__file__).resolve().parents[1] / "examples" / "witness"


class Witness:
    """A stored solution: ``x``, and what the solve that found it said (``solver``, ``status``,
    ``inaccurate``), so that a re-checked witness reports the same as the solve did."""

    __slots__ = ("x", "solver", "status", "inaccurate")

    def __init__(self, x: np.ndarray, solver: str, status: str, inaccurate: bool):
        self.x, self.solver, self.status, self.inaccurate = x, str(solver), str(status), bool(inaccurate)


class ProblemKey:
    """sha256 over the numbers of a problem, fed in the order it is built."""

    def __init__(self, *labels):
        self._h = hashlib.sha256(b"lpvctrl-analysis-witness-v1")
        self.add(*labels)

    def add(self, *parts) -> "ProblemKey":
        for p in parts:
            if hasattr(p, "tocsr"):  # a scipy sparse matrix: its structure and values
                p = p.tocsr()
                for a in (p.indptr, p.indices, p.data):
                    self._h.update(np.ascontiguousarray(a).tobytes())
                self._h.update(repr(p.shape).encode())
            elif isinstance(p, np.ndarray):
                a = np.ascontiguousarray(p, dtype=float)
                self._h.update(repr(a.shape).encode())
                self._h.update(a.tobytes())
            else:
                self._h.update(repr(p).encode())
            self._h.update(b"|")
        return self

    def hexdigest(self) -> str:
        return self._h.hexdigest()


def enabled() -> bool:
    return _DISABLED == 0 and os.environ.get("LPVCTRL_WITNESS", "1") != "0"


@contextmanager
def disabled() -> Iterator[None]:
    """Within the block every analysis is solved (no witness looked up or stored)."""
    global _DISABLED
    _DISABLED += 1
    try:
        yield
    finally:
        _DISABLED -= 1


def use_folder(folder: str | Path | None) -> Path | None:
    """Keep witnesses on disk in ``folder`` too (None: in memory only, unless $LPVCTRL_CACHE_DIR).
    Returns the folder used before, for the caller to restore when its command ends."""
    global _FOLDER
    before, _FOLDER = _FOLDER, (None if folder is None else Path(folder))
    return before


def cache_root() -> Path:
    """The one cache's folder: ``$LPVCTRL_CACHE_DIR`` if set, else ``renders/cache`` under the
    working directory (:func:`lpvctrl.synth.cache.default_cache_dir` is this function)."""
    return Path(os.environ.get("LPVCTRL_CACHE_DIR") or Path("renders") / "cache")


def _folder() -> Path | None:
    if _FOLDER is not None:
        return _FOLDER
    if os.environ.get("LPVCTRL_CACHE_DIR"):
        return cache_root() / "witness"
    return None


def lookup(key: str, size: int) -> Witness | None:
    """The stored witness of problem ``key`` if its ``x`` has ``size`` finite entries, else None.
    The caller re-checks it; nothing here vouches for it."""
    if not enabled():
        return None
    w = _MEMORY.get(key)
    if w is None:
        for folder in (_folder(), SHIPPED_FOLDER):
            w = _read(folder, key, size) if folder is not None else None
            if w is not None:
                break
        if w is None:
            return None
    if w.x.dtype != np.float64 or w.x.shape != (size,) or not np.all(np.isfinite(w.x)):
        return None
    _remember(key, w)
    return Witness(w.x.copy(), w.solver, w.status, w.inaccurate)


def _read(folder: Path, key: str, size: int) -> Witness | None:
    """The witness file of ``key`` in ``folder``, or None (absent, too large, unreadable or damaged:
    the problem is then solved instead)."""
    path = folder / f"{key}.npz"
    try:
        if not path.is_file() or path.stat().st_size > 4096 + 8 * min(size, MAX_WITNESS_ENTRIES):
            return None
        with np.load(path, allow_pickle=False) as z:
            return Witness(np.asarray(z["x"]), str(z["solver"][()])[:40], str(z["status"][()])[:80],
                           bool(z["inaccurate"][()]))
    except (OSError, ValueError, EOFError, KeyError, TypeError):
        return None


def store(key: str, x: np.ndarray, solver: str = "", status: str = "", inaccurate: bool = False) -> None:
    """Keep the witness ``x`` of problem ``key`` with what its solve said (in memory; on disk where
    a folder is set). A disk that cannot be written loses the disk copy only: the analysis result
    stands."""
    if not enabled() or x is None:
        return
    x = np.array(x, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(x)):
        return
    w = Witness(x, solver, status, inaccurate)
    _remember(key, w)

    def save(fh):
        np.savez(fh, x=x, solver=np.str_(w.solver), status=np.str_(w.status), inaccurate=np.bool_(w.inaccurate))

    _write(f"{key}.npz", save)


def _write(name: str, fill) -> None:
    """Write the file ``name`` into the disk folder (if one is set) atomically, ``fill(fh)`` giving
    its bytes; a disk that cannot be written loses the disk copy only."""
    folder = _folder()
    if folder is None:
        return
    from lpvctrl.atomic import atomic_output

    try:
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_output(folder / name) as tmp:
            with open(tmp, "wb") as fh:
                fill(fh)
    except OSError:
        pass


def mark_failed(key: str) -> None:
    """Remember that problem ``key`` gave no valid certificate: used for the reduced analysis form
    alone, whose failure only sends the caller to the equivalent Theta_het form, so the marker can
    cost a route, never a wrong answer. In memory, and as an empty ``KEY.failed`` file where a
    folder is set (the reduced form of the published VTOL gains fails after 25 s of two solvers:
    a later run, or a fresh clone with the shipped markers, goes to Theta_het at once)."""
    if not enabled():
        return
    _FAILED.add(key)
    _write(f"{key}.failed", lambda fh: None)  # an empty file


def failed(key: str) -> bool:
    if not enabled():
        return False
    if key in _FAILED:
        return True
    for folder in (_folder(), SHIPPED_FOLDER):
        if folder is not None and (folder / f"{key}.failed").is_file():
            _FAILED.add(key)
            return True
    return False


def _remember(key: str, w: Witness) -> None:
    _MEMORY[key] = w
    _MEMORY.move_to_end(key)
    while len(_MEMORY) > MEMORY_ENTRIES:
        _MEMORY.popitem(last=False)


def clear_memory() -> None:
    """Forget the witnesses (and failure markers) kept in memory (tests)."""
    _MEMORY.clear()
    _FAILED.clear()
