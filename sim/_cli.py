"""Small helpers shared by the ``python -m sim.*`` entry points (bad input, Ctrl-C)."""

from __future__ import annotations

import functools
import sys
from pathlib import Path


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
    return p


def entry_point(prog: str):
    """Decorate a ``main(argv)``: bad input (ValueError) is one line on stderr and exit code 2,
    Ctrl-C stops with exit code 130 and no traceback."""
    def deco(fn):
        @functools.wraps(fn)
        def main(argv=None) -> int:
            try:
                return fn(argv)
            except ValueError as exc:
                print(f"{prog}: error: {exc}", file=sys.stderr)
                return 2
            except KeyboardInterrupt:
                print(f"{prog}: interrupted", file=sys.stderr)
                return 130
        return main
    return deco
