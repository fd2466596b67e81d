"""Synthesis cache keyed by a hash of the plant file, the options and the library version.

A cached controller is reused only when its key matches; a stale entry (other plant data or
options) or a corrupt file is re-synthesised, and only certified controllers are ever stored.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
from pathlib import Path

from .controller import Controller, load_controller
from .plantfile import EXAMPLES, example_path, load_plant

__all__ = ["cache_key", "cached_synthesis"]


def _plant_bytes(plant: str) -> bytes:
    path = example_path(plant) if plant in EXAMPLES else Path(plant)
    if not path.is_file():
        raise ValueError(f"plant: {plant!r} is neither a known example {list(EXAMPLES)} nor an existing plant file")
    return path.read_bytes()


def _full_options(options: dict) -> dict:
    """The options with every default of :func:`lpvctrl.synth.synthesize` filled in, so that
    spelling a default out or leaving it implicit gives the same key."""
    import inspect

    from .synth import synthesize

    sig = inspect.signature(synthesize)
    unknown = set(options) - set(sig.parameters) - {"progress"}
    if unknown:
        raise ValueError(f"synthesis options: unknown {sorted(unknown)}; expected some of {list(sig.parameters)[1:]}")
    full = {k: p.default for k, p in sig.parameters.items() if p.default is not inspect.Parameter.empty}
    full.update(options)
    full.pop("progress", None)
    return full


def cache_key(plant: str, options: dict) -> str:
    """sha256 over the plant file's bytes, the synthesis options (defaults filled in) and the
    lpvctrl version."""
    from . import __version__

    h = hashlib.sha256()
    h.update(_plant_bytes(plant))
    h.update(json.dumps(_full_options(options), sort_keys=True, default=str).encode())
    h.update(__version__.encode())
    return h.hexdigest()


def cached_synthesis(plant: str, cache_dir: str | Path, *, progress: bool = False,
                     **options) -> tuple[Controller, list[tuple[int, float]], bool]:
    """(controller, gamma history, cache hit) for ``plant`` synthesised with ``options``.

    options are passed to :func:`lpvctrl.synth.synthesize` (mode, grid, solver, ...). The file is
    ``<cache_dir>/<plant stem>-<key[:12]>.json``. Raises CertificationError (nothing cached) if the
    new controller fails its certificate.
    """
    from .synth import synthesize

    key = cache_key(plant, options)
    name = Path(plant).stem
    path = Path(cache_dir) / f"{name}-{key[:12]}.json"
    if path.is_file():
        try:
            ctrl = load_controller(path)
            if ctrl.info.get("cache_key") == key and ctrl.info.get("certificate", {}).get("passed"):
                return ctrl, [tuple(h) for h in ctrl.info.get("history", [])], True
            reason = "its key or certificate does not match"
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            reason = f"it is corrupt ({exc})"
        print(f"synthesis cache: {path} is stale because {reason}; synthesising again", file=sys.stderr)
    res = synthesize(load_plant(plant), progress=progress, **options)
    ctrl = res.controller
    info = dict(ctrl.info, cache_key=key, plant_source=plant, history=[list(map(float, h)) for h in res.history])
    ctrl = dataclasses.replace(ctrl, info=info)
    ctrl.save(path)
    return ctrl, [tuple(h) for h in res.history], False
