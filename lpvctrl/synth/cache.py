"""The one synthesis cache, keyed by what produced the controller.

The key is a sha256 over the plant file's bytes, the synthesis options (defaults filled in), the
sources of every lpvctrl module that shapes a controller (:data:`SOURCE_PACKAGES`: editing any of
them invalidates the cache, whether or not anyone bumps ``__version__``) and the versions of the
numerical packages (cvxpy, the SDP solvers, numpy, scipy). A cached controller is reused only when
its key matches, its content hash (over gains, plant data and certificate: ``info.entry_sha256``)
is what the synthesis wrote, and the solver-free re-checks of :func:`recheck_entry` pass (gains
finite and shaped, the embedded plant the one asked for, the stored certificate's numbers
consistent, every frozen loop at the box vertices stable and no worse than the certificate
says). Anything else is a miss that is synthesised again, with a one-line reason on stderr; only
certified controllers are ever stored. Beside the entries, :func:`cached_certificate` keeps the
certificates of a cached controller under options its synthesis does not take (a scheduling
mismatch, a hold; ``<plant stem>-cert-<key[:12]>.json``, keyed by the controller's cache key and
those options, with a content hash). The default location is :func:`default_cache_dir` (``renders/cache`` under the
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

import numpy as np

from lpvctrl.atomic import write_json_atomic
from lpvctrl.lmi.witness import cache_root
from lpvctrl.model.controller import MAX_CONTROLLER_BYTES, Controller
from lpvctrl.model.plantfile import EXAMPLES, example_path, load_plant, max_plant_bytes, plant_sha256, read_capped

__all__ = ["cache_key", "full_options", "cached_synthesis", "cached_certificate", "code_fingerprint", "default_cache_dir",
           "SOURCE_PACKAGES", "entry_sha256", "recheck_entry", "certificate_sha256"]

#: lpvctrl subpackages whose code decides what a synthesis returns (plant reading, LMIs, solver
#: calls, recovery, certificate, pipeline); the simulators and the applications do not.
SOURCE_PACKAGES = ("model", "lmi", "certify", "synth")
#: distributions whose versions decide what a synthesis returns
NUMERIC_DISTRIBUTIONS = ("cvxpy", "clarabel", "sdpa-python", "scs", "numpy", "scipy")


def default_cache_dir() -> Path:
    """``$LPVCTRL_CACHE_DIR`` if set, else ``renders/cache`` under the working directory (the
    analysis witnesses live in its ``witness/`` folder, :mod:`lpvctrl.lmi.witness`)."""
    return cache_root()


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
    if not path.exists():
        raise ValueError(f"plant: {plant!r} is neither a known example {list(EXAMPLES)} nor an existing plant file")
    return read_capped(path, "plant file", max_plant_bytes())


def _full_options(options: dict) -> dict:
    """The options with every default of :func:`lpvctrl.synth.synthesize` filled in, so that
    spelling a default out or leaving it implicit gives the same key."""
    import inspect

    from lpvctrl.synth.pipeline import certificate_solver, synthesize

    sig = inspect.signature(synthesize)
    unknown = set(options) - set(sig.parameters) - {"progress"}
    if unknown:
        raise ValueError(f"synthesis options: unknown {sorted(unknown)}; expected some of {list(sig.parameters)[1:]}")
    full = {k: p.default for k, p in sig.parameters.items() if p.default is not inspect.Parameter.empty}
    full.update(options)
    full.pop("progress", None)
    # the solver synthesize() picks by default, spelled out: leaving it implicit or naming it is one key
    full["certify_solver"] = certificate_solver(full.get("certificate", "full"), full.get("certify_solver"))
    from lpvctrl.options import json_value

    return {k: json_value(v) for k, v in full.items()}  # a typed option keys as its JSON form


def full_options(options: dict) -> dict:
    """The synthesis options with every default of :func:`lpvctrl.synth.synthesize` filled in, in
    their JSON forms (what keys the cache and the shipped controllers)."""
    return _full_options(options)


def cache_key(plant: str, options: dict) -> str:
    """sha256 over the plant file's bytes, the synthesis options (defaults filled in) and
    :func:`code_fingerprint` (the sources that shape a controller and the solver versions)."""
    h = hashlib.sha256()
    h.update(_plant_bytes(plant))
    h.update(json.dumps(_full_options(options), sort_keys=True, default=str).encode())
    h.update(code_fingerprint().encode())
    return h.hexdigest()


def entry_sha256(data: dict) -> str:
    """sha256 over a cache entry's file data (everything: gains, plant data, certificate, key,
    history) except ``info.entry_sha256`` itself."""
    d = dict(data)
    d["info"] = {k: v for k, v in dict(d.get("info") or {}).items() if k != "entry_sha256"}
    text = json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def recheck_entry(ctrl: Controller, plant, key: str) -> str | None:
    """The solver-free checks a cache hit must pass; None if all pass, else the first reason.

    (The synthesis-LMI re-check needs the solution, which is not stored, and the analysis LMI
    needs a solver: a hit relies on the certificate having run when the entry was written, and
    these checks make sure the entry is still what that certificate was about.)
    """
    from lpvctrl.certify.dde import spectral_abscissa
    from lpvctrl.model.modal import closed_loop

    if ctrl.info.get("cache_key") != key:
        return "its key does not match"
    if ctrl.plant_data is None:
        return "it carries no plant data"
    if ctrl.plant_sha256 != plant_sha256(plant):
        return "its plant data is not the plant asked for"
    try:
        ctrl.check_plant(plant)
    except ValueError as exc:
        return str(exc)
    cert = ctrl.info.get("certificate")
    if not isinstance(cert, dict) or cert.get("passed") is not True:
        return "its certificate does not match (missing or not passed)"
    checks = cert.get("checks")
    if not isinstance(checks, list) or not checks or not all(isinstance(c, dict) and c.get("passed") is True
                                                             for c in checks):
        return "its certificate does not match (a check is missing or failed)"
    g, g_claim, g_cert = ctrl.gamma, cert.get("gamma_claimed"), cert.get("gamma_certified")
    num = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v > 0  # noqa: E731
    # the controller's gamma is the synthesis claim or, when the certificate certified less, that
    if g is None or not (num(g_claim) and num(g_cert)) or not g_cert <= g_claim * (1 + 1e-6) \
            or not g_cert * (1 - 1e-9) <= g <= g_claim * (1 + 1e-9):
        return (f"its certificate's numbers are inconsistent (gamma {g}, certificate claims {g_claim}, "
                f"certified {g_cert})")
    by_name = {c.get("name"): c for c in checks}
    stored_re = (by_name.get("frozen_spectrum") or {}).get("data", {}).get("max_re")
    peak = (by_name.get("frozen_hinf") or {}).get("data", {}).get("peak")
    if not isinstance(stored_re, (int, float)) or not isinstance(peak, (int, float)) or peak > g_claim * (1 + 1e-9):
        return "its certificate's frozen-loop numbers are missing or exceed gamma"
    # the vertices x lam ends x tau ends are points of the certificate's frozen grid: their
    # rightmost root cannot be to the right of what the certificate recorded over that grid
    worst = -np.inf
    for rho in plant.box.vertices():
        gains = ctrl.at(rho)
        for lam in dict.fromkeys(plant.lam_range):
            cl = closed_loop(plant, gains, rho, lam)
            for tau in dict.fromkeys((0.0, plant.delay.tau_bar)):
                worst = max(worst, spectral_abscissa(cl.A1, cl.A2, tau))
    if not worst < 0 or worst > stored_re + 1e-6 * max(1.0, abs(stored_re)):
        return (f"its gains do not match its certificate (rightmost frozen root at the vertices {worst:.6g}, "
                f"certificate {stored_re:.6g})")
    return None


def _read_entry(path: Path, plant, key: str) -> tuple[Controller | None, str]:
    try:
        raw = read_capped(path, "cache entry", MAX_CONTROLLER_BYTES)
        data = json.loads(raw.decode("utf-8"))
        if not isinstance(data, dict) or not isinstance(data.get("info"), dict):
            return None, "it is corrupt (not a controller file)"
        stored = data["info"].get("entry_sha256")
        if stored != entry_sha256(data):
            return None, ("its content hash does not match (edited after it was written)" if stored
                          else "it has no content hash (written by an older version)")
        ctrl = Controller.from_dict(data, source=str(path))
    except (ValueError, KeyError, TypeError, AttributeError, RecursionError) as exc:
        return None, f"it is corrupt ({str(exc)[:200]})"
    reason = recheck_entry(ctrl, plant, key)
    if reason:
        return None, reason
    return ctrl._set_record(f"recorded, not re-checked (synthesis cache entry {path.name}: its hashes and the "
                            "solver-free re-checks passed, the analysis LMI not re-solved)"), ""


def cached_synthesis(plant: str, cache_dir: str | Path | None = None, *, progress: bool = False,
                     **options) -> tuple[Controller, list[tuple[int, float]], bool]:
    """(controller, gamma history, cache hit) for ``plant`` synthesised with ``options``.

    options are passed to :func:`lpvctrl.synth.synthesize` (mode, grid, solver, ...). The file is
    ``<cache_dir>/<plant stem>-<key[:12]>.json``. A hit must pass the content hash and
    :func:`recheck_entry`; a miss is synthesised again with a one-line reason on stderr. Raises
    CertificationError (nothing cached) if the new controller fails its certificate. The cache
    folder is checked before any work; an entry is filled under a file lock (``ENTRY.json.lock``,
    the ``filelock`` package), so that processes asking for the same entry at once synthesise it
    once: the others wait and read it.
    """
    from lpvctrl.atomic import check_output_path

    # the cache folder checked before the work (a $LPVCTRL_CACHE_DIR naming a file failed after it)
    what = "$LPVCTRL_CACHE_DIR" if cache_dir is None and os.environ.get("LPVCTRL_CACHE_DIR") else "cache folder"
    cache_dir = default_cache_dir() if cache_dir is None else cache_dir
    check_output_path(cache_dir, what, directory=True)
    key = cache_key(plant, options)
    name = Path(plant).stem
    path = Path(cache_dir) / f"{name}-{key[:12]}.json"
    p = load_plant(plant)
    if path.exists():
        ctrl, reason = _read_entry(path, p, key)
        if ctrl is not None:
            return ctrl, [tuple(h) for h in ctrl.info.get("history", [])], True
    # one process fills an entry, the others wait for it and read it (three processes into one
    # empty cache used to synthesise three times); the lock is the file beside the entry
    from filelock import FileLock, Timeout

    Path(cache_dir).mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(path) + ".lock")
    try:
        lock.acquire(timeout=0)
    except Timeout:
        print(f"synthesis cache: another process is synthesising {path.name}; waiting for it", file=sys.stderr)
        lock.acquire()
    try:
        return _fill(path, plant, p, key, progress, options)
    finally:
        lock.release()


def _fill(path: Path, plant: str, p, key: str, progress: bool, options: dict):
    """The entry at ``path`` (the cache lock held): read it if another process wrote it while we
    waited, else synthesise and write it."""
    from lpvctrl.synth.pipeline import synthesize

    if path.exists():
        ctrl, reason = _read_entry(path, p, key)
        if ctrl is not None:
            return ctrl, [tuple(h) for h in ctrl.info.get("history", [])], True
        print(f"synthesis cache: {path} not used because {reason}; synthesising again", file=sys.stderr)
    seeded = _from_shipped(path, plant, p, key, options)
    if seeded is not None:
        return seeded, [tuple(h) for h in seeded.info.get("history", [])], True
    res = synthesize(p, progress=progress, **options)
    ctrl = res.controller.with_plant(p)
    info = dict(ctrl.info, cache_key=key, history=[list(map(float, h)) for h in res.history])
    info.pop("entry_sha256", None)
    ctrl = dataclasses.replace(ctrl, info=info)
    data = ctrl.to_dict()
    data["info"]["entry_sha256"] = entry_sha256(data)
    write_json_atomic(data, path)
    return ctrl, [tuple(h) for h in res.history], False


def _from_shipped(path: Path, plant: str, p, key: str, options: dict) -> Controller | None:
    """The shipped certified controller of this plant and these options (:mod:`lpvctrl.synth.shipped`:
    checked by content, its held-loop certificate computed in this run from the stored
    multipliers), written into the cache as the entry at ``path``; None if there is none or it
    fails (with its reason on stderr)."""
    from lpvctrl.synth import shipped

    full = _full_options(options)
    sc = shipped.find(plant, p, full)
    if sc is None:
        return None
    try:
        ctrl, cert = sc.controller(p, full)
    except ValueError as exc:
        print(f"shipped controller {sc.path.name} not used because {exc}; synthesising", file=sys.stderr)
        return None
    info = dict(ctrl.info, certificate=cert.to_dict(), coverage=cert.coverage.to_dict(), cache_key=key,
                shipped=sc.path.name)
    info.pop("entry_sha256", None)
    ctrl = dataclasses.replace(ctrl.with_plant(p), info=info, gamma=float(cert.gamma_certified))
    data = ctrl.to_dict()
    data["info"]["entry_sha256"] = entry_sha256(data)
    write_json_atomic(data, path)
    return ctrl._set_record(f"certified in this run (shipped controller {sc.path.name}: its held-loop certificate "
                            "re-checked from the stored multipliers by numpy, no solver)")


def certificate_sha256(cert: dict) -> str:
    """sha256 of a cached certificate (everything but its own ``sha256``)."""
    text = json.dumps({k: v for k, v in cert.items() if k != "sha256"}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def _options_text(opts: dict) -> str:
    """Certificate options in a line (4 significant digits; the model error's size and where, not its region)."""
    out = []
    for k, v in opts.items():
        if k == "model_error" and isinstance(v, dict):
            v = f"{float(v.get('size', float('nan'))):.4g} on the {v.get('on', '?')}"
        elif isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, (list, tuple)):
            v = ", ".join(f"{x:.4g}" if isinstance(x, float) else str(x) for x in v)
        out.append(f"{k.replace('_', ' ')} {v}")
    return "; ".join(out) or "defaults"


def cached_certificate(name: str, plant, ctrl: Controller, options: dict, cache_dir: str | Path | None = None,
                       *, progress: bool = False) -> tuple[dict, str]:
    """(certificate as a dict, note) of the cached controller ``ctrl`` (from :func:`cached_synthesis`
    of the plant file ``name``) on ``plant`` under certificate ``options`` its synthesis does not
    take: ``delay_rate``, ``region``, ``mismatch``, ``controller_rho`` for
    :func:`lpvctrl.certify.certify` (whole box), or with ``hold`` (s) the held-loop certificate
    :func:`lpvctrl.certify.hold_certificate` of the plant-side ``mismatch``.

    The file is ``<cache_dir>/<name stem>-cert-<key[:12]>.json``, key = sha256 over the
    controller's cache key and ``options``; it is used only when its key matches, it passed and
    its content hash (:func:`certificate_sha256`) is what was written (anything else: certified
    again). Raises CertificationError (nothing cached) when the certificate fails. The note says
    which: "certified in this run" or "recorded, not re-checked (...)".
    """
    from lpvctrl.synth.pipeline import CertificationError

    key = hashlib.sha256(json.dumps([ctrl.info.get("cache_key"), options], sort_keys=True,
                                    default=str).encode()).hexdigest()[:12]
    path = Path(default_cache_dir() if cache_dir is None else cache_dir) / f"{Path(name).stem}-cert-{key}.json"
    cert = None
    if path.is_file():
        try:
            cert = json.loads(read_capped(path, "certificate cache entry", MAX_CONTROLLER_BYTES).decode("utf-8"))
            if cert.get("key") != key or not cert.get("passed") or cert.get("sha256") != certificate_sha256(cert):
                cert = None  # another key, not passed, or edited after it was written: certify again
        except (ValueError, OSError, AttributeError):
            cert = None
    if cert is not None:
        return cert, f"recorded, not re-checked (certificate cache {path.name}; its hash matches)"
    opts = dict(options)
    if progress:
        print(f"certificate of {name} ({_options_text(opts)}; whole box) ...", file=sys.stderr, flush=True)
    from lpvctrl.certify.certificate import certify, hold_certificate

    note = "certified in this run"
    hold = opts.pop("hold", None)
    c = _shipped_certificate(name, plant, ctrl, options) if hold else None
    if c is not None:
        note = f"certified in this run (shipped multipliers of {Path(name).stem}, re-checked by numpy, no solver)"
    elif hold:  # the controller is for a held u: so is its certificate
        c = hold_certificate(plant, ctrl, float(hold), mismatch=opts.get("mismatch"), model_error=opts.get("model_error"))
    else:
        c = certify(plant, ctrl, synthesis_points_per_axis=2, gamma_claim=None, **opts)
    if not c.passed:
        raise CertificationError(f"no certificate of {name} with {options}:\n" + c.summary(), None)
    cert = dict(c.to_dict(), key=key, options=options)
    cert["sha256"] = certificate_sha256(cert)
    write_json_atomic(cert, path)
    return cert, note


def _shipped_certificate(name: str, plant, ctrl: Controller, options: dict):
    """The held-loop certificate of ``ctrl`` under ``options`` from the multipliers shipped with its
    plant (computed in this run; None when none match these gains and options, or they fail)."""
    from lpvctrl.synth import shipped

    sc = shipped.find(name, plant, None)
    if sc is None:
        return None
    try:
        c = sc.certificate(plant, ctrl, options)
    except ValueError as exc:
        print(f"shipped controller {sc.path.name}: its certificate not used because {exc}", file=sys.stderr)
        return None
    if c is not None and not c.passed:
        print(f"shipped controller {sc.path.name}: its certificate does not hold here; certifying", file=sys.stderr)
        return None
    return c
