"""The one synthesis cache, keyed by what produced the controller.

The key is a sha256 over the plant file's bytes, the synthesis options (defaults filled in), the
sources of every lpvctrl module that shapes a controller (:data:`SOURCE_PACKAGES`: editing any of
them invalidates the cache, whether or not anyone bumps ``__version__``) and the versions of the
numerical packages (cvxpy, the SDP solvers, numpy, scipy). A cached controller is reused only when
its key matches; a stale entry or a corrupt file is re-synthesised, and only certified controllers
are ever stored. The default location is :func:`default_cache_dir` (``renders/cache`` under the
working directory, or ``$LPVCTRL_CACHE_DIR``); the demo, the examples table and the figures share it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from lpvctrl.model.controller import Controller, load_controller
from lpvctrl.model.plantfile import EXAMPLES, example_path, load_plant

__all__ = ["cache_key", "cached_synthesis", "code_fingerprint", "default_cache_dir", "SOURCE_PACKAGES"]

#: lpvctrl subpackages whose code decides what a synthesis returns (plant reading, LMIs, solver
#: calls, recovery, certificate, pipeline); the simulators and the applications do not.
SOURCE_PACKAGES = ("model", "lmi", "certify", "synth")
#: distributions whose versions decide what a synthesis returns
NUMERIC_DISTRIBUTIONS = ("cvxpy", "clarabel", "sdpa-python", "scs", "numpy", "scipy")


def default_cache_dir() -> Path:
    """``$LPVCTRL_CACHE_DIR`` if set, else ``renders/cache`` under the working directory."""
    return Path(os.environ.get("LPVCTRL_CACHE_DIR") or Path("renders") / "cache")


@lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """sha256 over the sources of :data:`SOURCE_PACKAGES` (path and bytes of every ``.py`` file,
    in sorted order) and the installed versions of :data:`NUMERIC_DISTRIBUTIONS`."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for pkg in SOURCE_PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
    for dist in NUMERIC_DISTRIBUTIONS:
        try:
            version = metadata.version(dist)
        except metadata.PackageNotFoundError:
            version = "absent"
        h.update(f"{dist}=={version}".encode())
    return h.hexdigest()


def _plant_bytes(plant: str) -> bytes:
    path = example_path(plant) if plant in EXAMPLES else Path(plant)
    if not path.is_file():
        raise ValueError(f"plant: {plant!r} is neither a known example {list(EXAMPLES)} nor an existing plant file")
    return path.read_bytes()


def _full_options(options: dict) -> dict:
    """The options with every default of :func:`lpvctrl.synth.synthesize` filled in, so that
    spelling a default out or leaving it implicit gives the same key."""
    import inspect

    from lpvctrl.synth.pipeline import synthesize

    sig = inspect.signature(synthesize)
    unknown = set(options) - set(sig.parameters) - {"progress"}
    if unknown:
        raise ValueError(f"synthesis options: unknown {sorted(unknown)}; expected some of {list(sig.parameters)[1:]}")
    full = {k: p.default for k, p in sig.parameters.items() if p.default is not inspect.Parameter.empty}
    full.update(options)
    full.pop("progress", None)
    return full


def cache_key(plant: str, options: dict) -> str:
    """sha256 over the plant file's bytes, the synthesis options (defaults filled in) and
    :func:`code_fingerprint` (the sources that shape a controller and the solver versions)."""
    h = hashlib.sha256()
    h.update(_plant_bytes(plant))
    h.update(json.dumps(_full_options(options), sort_keys=True, default=str).encode())
    h.update(code_fingerprint().encode())
    return h.hexdigest()


def cached_synthesis(plant: str, cache_dir: str | Path | None = None, *, progress: bool = False,
                     **options) -> tuple[Controller, list[tuple[int, float]], bool]:
    """(controller, gamma history, cache hit) for ``plant`` synthesised with ``options``.

    options are passed to :func:`lpvctrl.synth.synthesize` (mode, grid, solver, ...). The file is
    ``<cache_dir>/<plant stem>-<key[:12]>.json``. Raises CertificationError (nothing cached) if the
    new controller fails its certificate.
    """
    from lpvctrl.synth.pipeline import synthesize

    cache_dir = default_cache_dir() if cache_dir is None else cache_dir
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
