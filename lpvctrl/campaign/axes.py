"""What a campaign spec and its engines share (:mod:`lpvctrl.campaign.spec`,
:mod:`lpvctrl.campaign.tasks`): the :class:`Axis` an engine declares, and :func:`suggest` for
the nearest valid name in an error. Its own module so that the spec may resolve its engine and
the engines may declare their axes without the two importing each other."""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Axis", "suggest"]


def suggest(key: str, valid) -> str:
    """' (did you mean 'x'?)' for the closest valid name, or ''."""
    close = difflib.get_close_matches(str(key), list(valid), n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


@dataclass(frozen=True)
class Axis:
    """One axis an engine understands: type ("int", "float", "str", "float?" = float or "none"),
    default value and a one-line doc."""

    type: str
    default: Any
    doc: str
    choices: tuple[str, ...] = ()

    def coerce(self, field_name: str, v):
        """v checked and converted to this axis' type; ValueError naming the field otherwise."""
        t = self.type
        if t.endswith("?") and (v is None or (isinstance(v, str) and v == "none")):
            return "none"
        base = t.rstrip("?")
        if base == "int":
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"{field_name}: expected an integer, given {v!r}")
            return int(v)
        if base == "float":
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                alt = " or 'none'" if t.endswith("?") else ""
                raise ValueError(f"{field_name}: expected a finite number{alt}, given {v!r}")
            return float(v)
        if base == "str":
            if not isinstance(v, str):
                raise ValueError(f"{field_name}: expected a string, given {v!r}")
            if self.choices and v not in self.choices:
                raise ValueError(f"{field_name}: expected one of {list(self.choices)}, given {v!r}{suggest(v, self.choices)}")
            return v
        raise AssertionError(t)
