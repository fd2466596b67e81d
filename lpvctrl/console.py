"""What a person reads: progress bars and human-readable numbers (the bottom layer, no heavy imports).

Progress bars go to stderr and only where a person watches it: ``progress=True`` shows one when
stderr is a terminal, ``progress="always"`` (the commands' ``--progress``) shows one anywhere,
``False`` or ``None`` never. A log file therefore gets no carriage-return refreshes. Numbers meant
for a person are printed at 4 significant digits (:func:`fmt`); JSON files keep full precision.
"""

from __future__ import annotations

import math
import sys

__all__ = ["progress_bar", "wants_bar", "fmt", "progress_option"]


def wants_bar(progress, stream=None) -> bool:
    """True if a bar should be drawn for this ``progress`` setting on ``stream`` (stderr)."""
    if progress == "always":
        return True
    if not progress:
        return False
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or a replaced stream
        return False


def progress_bar(progress, total: int, desc: str, unit: str, leave: bool = True, mininterval: float = 0.5):
    """A tqdm bar on stderr, or None where :func:`wants_bar` says no (see the module docstring)."""
    if not wants_bar(progress):
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=leave, mininterval=mininterval, file=sys.stderr)


def progress_option(args) -> bool | str:
    """The ``progress`` setting of a command from its ``--quiet`` / ``--progress`` flags."""
    if getattr(args, "quiet", False):
        return False
    return "always" if getattr(args, "progress", False) else True


def fmt(x, digits: int = 4) -> str:
    """A number for a person: ``digits`` significant digits (0.3023515617178606 -> '0.3024',
    0.44999999999999996 -> '0.45'), 'inf' and 'nan' as such; anything else as ``str``."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.{digits}g}"
