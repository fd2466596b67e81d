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
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RESULTS_FORMAT", "ResultStore", "create_store", "open_results", "controller_sha256", "git_commit"]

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
    ds.attrs.update({"format": RESULTS_FORMAT, **attrs, "errors": "{}"})
    ch = _chunks(shape)
    enc = {v: {"chunks": ch} for v in data}
    ds.to_zarr(str(path), mode="w", consolidated=False, zarr_format=2, encoding=enc)


class ResultStore:
    """Batched writer on an existing store (only the client writes)."""

    def __init__(self, path: str | Path, spec, metrics: dict[str, str]):
        import zarr

        self.path = Path(path)
        self.group = zarr.open_group(str(path), mode="r+", zarr_format=2)
        self.shape = spec.shape
        self.metrics = list(metrics)
        self._pending: list[dict] = []
        self.errors = json.loads(self.group.attrs.get("errors", "{}"))

    def done_mask(self) -> np.ndarray:
        return np.asarray(self.group["done"][...], bool)

    def add(self, result: dict) -> None:
        self._pending.append(result)

    @property
    def pending(self) -> int:
        return len(self._pending)

    def flush(self) -> int:
        """Write the pending results (metrics, then status and errors, then ``done``)."""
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


def open_results(path: str | Path):
    """The results as an xarray Dataset (loaded), with ``attrs['errors']`` parsed to a dict."""
    import xarray as xr

    path = Path(path)
    if not (path / ".zgroup").is_file():
        raise ValueError(f"results: {str(path)!r} is not a campaign results store (no zarr group there)")
    ds = xr.open_zarr(str(path), consolidated=False, zarr_format=2).load()
    if ds.attrs.get("format") != RESULTS_FORMAT:
        raise ValueError(f"results {path}: format: expected {RESULTS_FORMAT!r}, given {ds.attrs.get('format')!r}")
    ds.attrs["errors"] = json.loads(ds.attrs.get("errors", "{}"))
    return ds
