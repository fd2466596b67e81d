"""The results store: an xarray Dataset over the sweep axes, in zarr (format 2), written in batches.

Layout of ``RESULTS.zarr``:

* dimensions: the spec's grid axes (in spec order) and ``draw``; coordinates: the grid values,
  the draw index, the random axes' values over ``draw`` (and the drawn ``seed``);
* data variables over all dimensions: every metric of the engine (float64), ``status`` (int8:
  -1 not run, 0 ok, 1 diverged, 2 failed; :data:`lpvctrl.campaign.tasks.STATUS`), ``seconds``
  (wall time of the task on its worker, float64; the one field that differs between reruns) and
  ``done`` (bool);
* attributes: ``format``, ``spec`` (canonical JSON of the spec), ``spec_digest``, ``engine``,
  ``plant``, ``controller``, ``controller_sha256``, ``gamma_certified`` (nan when not certified)
  and what it covers, ``lpvctrl_version``, ``git_commit``, the metric docs, and ``errors``
  ({flat scenario index: error text} for failed scenarios).

Crash safety: zarr's local store replaces each chunk file atomically (write to a temporary file,
then rename), and a batch writes its metrics first and its ``done`` flags last. An interruption
therefore loses at most the batch in flight: its scenarios read as not done and rerun on resume.

Integrity: every chunk of every data variable is written (also chunks equal to the fill value;
attribute ``all_chunks_written``), so a chunk file that is missing or does not decode is damage,
not an empty chunk. A resume (:class:`ResultStore`) checks every chunk first: the scenarios of a
lost chunk are marked not done and run again (a deleted metrics chunk used to leave them "done"
with NaN metrics); a report (:func:`open_results`) refuses a damaged store in one line. Missing or
unreadable metadata (``.zgroup``, ``.zattrs``, a variable's ``.zarray``) is a one-line error
naming the file.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RESULTS_FORMAT", "ResultStore", "create_store", "open_results", "controller_sha256", "git_commit",
           "chunk_damage", "data_variables", "attrs_sha256", "check_attrs"]

RESULTS_FORMAT = "lpvctrl-campaign-results/1"


def controller_sha256(ctrl) -> str:
    """sha256 over what shapes a controller's behaviour: plant name, parameters, box, gains."""
    h = hashlib.sha256()
    h.update(json.dumps({"plant": ctrl.plant_name, "params": list(ctrl.params), "lower": ctrl.lower.tolist(),
                         "upper": ctrl.upper.tolist()}, sort_keys=True).encode())
    for k in sorted(ctrl.gains):
        h.update(k.encode())
        h.update(np.ascontiguousarray(np.asarray(ctrl.gains[k], dtype="<f8")).tobytes())
    return h.hexdigest()


def git_commit() -> str:
    """HEAD of the checkout lpvctrl runs from (with '+dirty' for uncommitted changes), or 'unknown'."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _chunks(shape: tuple[int, ...]) -> tuple[int, ...]:
    grid = int(np.prod(shape[:-1])) if len(shape) > 1 else 1
    return tuple(shape[:-1]) + (max(1, min(shape[-1], 200_000 // max(1, grid))),)


def create_store(path: str | Path, spec, metrics: dict[str, str], attrs: dict[str, Any]) -> None:
    """Write an empty results store for ``spec`` (nothing done) at ``path``."""
    import xarray as xr

    dims, shape = spec.dims, spec.shape
    coords: dict[str, Any] = {k: (k, np.asarray(v)) for k, v in spec.grid.items()}
    coords["draw"] = ("draw", np.arange(spec.draws))
    for k, v in spec.random_values().items():
        arr = np.asarray(list(v)) if v.dtype == object else v
        coords[f"{k}" if k not in spec.grid else f"random_{k}"] = ("draw", arr)
    data = {m: (dims, np.full(shape, np.nan)) for m in metrics}
    data["status"] = (dims, np.full(shape, -1, np.int8))
    data["seconds"] = (dims, np.full(shape, np.nan))
    data["done"] = (dims, np.zeros(shape, bool))
    ds = xr.Dataset(data, coords=coords)
    for m, doc in metrics.items():
        ds[m].attrs["doc"] = doc
    ds["status"].attrs["doc"] = "-1 not run, 0 ok, 1 diverged, 2 failed (see attrs['errors'])"
    ds["seconds"].attrs["doc"] = "wall time of the task on its worker, s (not reproducible)"
    ds.attrs.update({"format": RESULTS_FORMAT, **attrs, "errors": "{}", "all_chunks_written": 1})
    ds.attrs["attrs_sha256"] = attrs_sha256(ds.attrs)
    ch = _chunks(shape)
    enc = {v: {"chunks": ch} for v in data}
    ds.to_zarr(str(path), mode="w", consolidated=False, zarr_format=2, encoding=enc, write_empty_chunks=True)


# -- integrity -------------------------------------------------------------------------------
#: attributes a run changes (the errors of failed scenarios) and the hash itself
_MUTABLE_ATTRS = ("errors", "attrs_sha256")


def _norm(v):
    """JSON-like data in one spelling (NaN and infinities as strings, tuples as lists, numpy
    scalars as Python numbers), whichever way zarr wrote and read them."""
    if isinstance(v, dict):
        return {str(k): _norm(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_norm(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return "NaN" if np.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
    return v


def attrs_sha256(attrs) -> str:
    """sha256 over a store's attributes but its errors: the spec, the certified gamma and what it
    covers, the controller's hash, versions (a record the report prints as true)."""
    d = {k: v for k, v in dict(attrs).items() if k not in _MUTABLE_ATTRS}
    return hashlib.sha256(json.dumps(_norm(d), sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def check_attrs(path: str | Path, attrs) -> None:
    """ValueError when a store's attributes do not match the hash written with them (a store
    written before the hash has none and passes)."""
    stored = dict(attrs).get("attrs_sha256")
    if stored is not None and stored != attrs_sha256(attrs):
        raise ValueError(f"results store {str(path)!r}: its attributes (spec, gamma_certified, gamma_covers, ...) "
                         "were edited after it was written (attrs_sha256 does not match); start afresh with another --out")
def _damaged(path: Path, what: str) -> ValueError:
    return ValueError(f"results store {str(path)!r} is damaged: {what}; it cannot be resumed or reported "
                      "(start afresh with another --out)")


def _json_file(path: Path, store: Path) -> dict:
    rel = path.relative_to(store)
    if not path.is_file():
        raise _damaged(store, f"{rel} is missing")
    try:
        d = json.loads(path.read_text())
    except (ValueError, OSError) as exc:
        raise _damaged(store, f"{rel} is not readable JSON ({str(exc)[:100]})") from None
    if not isinstance(d, dict):
        raise _damaged(store, f"{rel} is not a JSON table")
    return d


def data_variables(path: str | Path) -> list[str]:
    """The data variables a results store must hold: its metrics, status, seconds and done
    (from its attributes); ValueError naming the file when its metadata is missing or unreadable."""
    path = Path(path)
    _json_file(path / ".zgroup", path)
    attrs = _json_file(path / ".zattrs", path)
    metrics = attrs.get("metrics")
    if not isinstance(metrics, dict):
        raise _damaged(path, ".zattrs has no 'metrics' table")
    return list(metrics) + ["status", "seconds", "done"]


def chunk_damage(path: str | Path, names: list[str] | None = None) -> list[tuple[str, tuple, str]]:
    """(variable, chunk index, "missing" or "does not decode (...)") for every damaged chunk of the
    store's data variables (all of them read once). A missing chunk of a metric, status or seconds
    is damage where ``done`` says its scenarios finished; a missing ``done`` chunk in a store that
    writes every chunk (``all_chunks_written``)."""
    import itertools

    import zarr

    path = Path(path)
    names = data_variables(path) if names is None else names
    complete = bool(_json_file(path / ".zattrs", path).get("all_chunks_written"))
    group = zarr.open_group(str(path), mode="r", zarr_format=2)
    out = []
    done = None
    for name in ["done"] + [n for n in names if n != "done"]:
        meta = _json_file(path / name / ".zarray", path)
        try:
            shape, chunks = tuple(meta["shape"]), tuple(meta["chunks"])
            sep = meta.get("dimension_separator") or "."
        except (KeyError, TypeError):
            raise _damaged(path, f"{name}/.zarray has no shape or chunks") from None
        arr = group[name]
        if done is None:
            done = np.zeros(shape, bool)
        for idx in itertools.product(*(range(-(-n // c)) for n, c in zip(shape, chunks))):
            region = tuple(slice(i * c, (i + 1) * c) for i, c in zip(idx, chunks))
            if not (path / name / sep.join(map(str, idx))).is_file():
                if (complete if name == "done" else bool(done[region].any())):
                    out.append((name, idx, "missing"))
                continue
            try:
                block = arr.get_block_selection(idx)
            except Exception as exc:  # noqa: BLE001 - whatever the codec raises on a truncated chunk
                out.append((name, idx, f"does not decode ({type(exc).__name__}: {str(exc)[:60]})"))
                continue
            if name == "done":
                done[region] = np.asarray(block, bool)
    return out


def _describe(damage) -> str:
    shown = ", ".join(f"{n}/{'.'.join(map(str, i))} {why}" for n, i, why in damage[:3])
    return shown + (f" and {len(damage) - 3} more" if len(damage) > 3 else "")


class ResultStore:
    """Batched writer on an existing store (only the client writes)."""

    def __init__(self, path: str | Path, spec, metrics: dict[str, str]):
        import zarr

        self.path = Path(path)
        self.shape = spec.shape
        self.metrics = list(metrics)
        self.lost = self._repair(self.metrics + ["status", "seconds", "done"])
        self.group = zarr.open_group(str(path), mode="r+", zarr_format=2)
        self._pending: list[dict] = []
        try:
            self.errors = json.loads(self.group.attrs.get("errors", "{}"))
        except ValueError:
            raise _damaged(self.path, ".zattrs 'errors' is not JSON") from None

    def _repair(self, names: list[str]) -> tuple[int, str]:
        """Check every chunk before a resume; the scenarios of a missing or undecodable chunk are
        marked not done (so they run again) and the damaged chunk files removed. Returns (number
        of scenarios that were done and are now to be redone, description of the damage)."""
        import zarr

        damage = chunk_damage(self.path, names)
        if not damage:
            return 0, ""
        group = zarr.open_group(str(self.path), mode="r+", zarr_format=2)
        chunks = group["done"].chunks
        redo = np.zeros(self.shape, bool)
        for name, idx, why in damage:
            redo[tuple(slice(i * c, (i + 1) * c) for i, c in zip(idx, chunks))] = True
            if why != "missing":
                sep = (json.loads((self.path / name / ".zarray").read_text()).get("dimension_separator") or ".")
                (self.path / name / sep.join(map(str, idx))).unlink(missing_ok=True)
        # the damaged files are gone: what remains reads as written, a lost chunk as its fill value
        done_lost = any(n == "done" for n, _, _ in damage)
        was_done = np.asarray(group["done"][...], bool)
        lost = int(redo.sum()) if done_lost else int((redo & was_done).sum())
        with zarr.config.set({"array.write_empty_chunks": True}):
            group["done"][...] = was_done & ~redo
            group["status"][...] = np.where(redo, -1, np.asarray(group["status"][...])).astype(np.int8)
        return lost, _describe(damage)

    def done_mask(self) -> np.ndarray:
        return np.asarray(self.group["done"][...], bool)

    def add(self, result: dict) -> None:
        self._pending.append(result)

    @property
    def pending(self) -> int:
        return len(self._pending)

    def _flush(self) -> int:
        if not self._pending:
            return 0
        batch, self._pending = self._pending, []
        flat = np.array([r["index"] for r in batch])
        pos = np.unravel_index(flat, self.shape)
        for m in self.metrics:
            self.group[m].vindex[pos] = np.array([float(r["metrics"].get(m, np.nan)) for r in batch])
        self.group["seconds"].vindex[pos] = np.array([r["seconds"] for r in batch])
        self.group["status"].vindex[pos] = np.array([r["status"] for r in batch], np.int8)
        changed = False
        for r in batch:
            key = str(r["index"])
            if r["status"] == 2:
                self.errors[key] = r["error"]
                changed = True
            elif key in self.errors:
                del self.errors[key]
                changed = True
        if changed:
            self.group.attrs["errors"] = json.dumps(self.errors, sort_keys=True)
        self.group["done"].vindex[pos] = np.ones(len(batch), bool)
        return len(batch)

    def flush(self) -> int:
        """Write the pending results (metrics, then status and errors, then ``done``), every
        chunk written, also one equal to the fill value (a missing chunk file is then damage)."""
        import zarr

        with zarr.config.set({"array.write_empty_chunks": True}):
            return self._flush()


def open_results(path: str | Path):
    """The results as an xarray Dataset (loaded), with ``attrs['errors']`` parsed to a dict."""
    import xarray as xr

    path = Path(path)
    if not (path / ".zgroup").is_file():
        raise ValueError(f"results: {str(path)!r} is not a campaign results store (no zarr group there)")
    damage = chunk_damage(path)  # before loading: a truncated chunk was a blosc traceback, a deleted one NaN
    if damage:
        raise ValueError(f"results store {str(path)!r} is damaged: {_describe(damage)}; rerun the campaign with "
                         "the same --out to recompute the scenarios they held, then report")
    try:
        ds = xr.open_zarr(str(path), consolidated=False, zarr_format=2).load()
    except Exception as exc:  # noqa: BLE001 - a damaged store whatever zarr or xarray raise
        raise _damaged(path, f"{type(exc).__name__}: {str(exc)[:120]}") from None
    check_attrs(path, ds.attrs)
    if ds.attrs.get("format") != RESULTS_FORMAT:
        raise ValueError(f"results {path}: format: expected {RESULTS_FORMAT!r}, given {ds.attrs.get('format')!r}")
    ds.attrs["errors"] = json.loads(ds.attrs.get("errors", "{}"))
    return ds
