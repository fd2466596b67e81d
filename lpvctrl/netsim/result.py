"""The result of a network run (:mod:`lpvctrl.netsim.network`): :class:`SimResult`, its arrays
(:data:`RESULT_FIELDS`, time first) and the run file (.npz) it saves and :func:`load_run` reads."""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["SimResult", "load_run", "RESULT_FIELDS"]

#: Arrays in a run file, time axis first.
RESULT_FIELDS = {
    "t": "(T,) time, s",
    "x": "(T, N, n) plant states",
    "xk": "(T, N, n) controller states",
    "u": "(T, N, nu) control inputs",
    "y": "(T, N, ny) measurements",
    "z": "(T, N, nz) performance outputs",
    "w": "(T, N, nw) disturbances",
    "sigma": "(T,) topology index (0-based into the pattern family)",
    "rho": "(T, N, s) scheduling parameters of each agent's plant (rho_bar + delta_i)",
    "rho_common": "(T, s) common scheduling rho_bar (drives the delay; the controllers' with controller_rho='common')",
    "tau": "(T,) delay, s",
}


@dataclass
class SimResult:
    """A finished run. Arrays (time first), see RESULT_FIELDS; meta: JSON-able dict;
    z_l2, w_l2: ||z||_2 and ||w||_2 over the whole run (trapezoid on every step, all agents)."""
    t: np.ndarray
    x: np.ndarray
    xk: np.ndarray
    u: np.ndarray
    y: np.ndarray
    z: np.ndarray
    w: np.ndarray
    sigma: np.ndarray
    rho: np.ndarray
    tau: np.ndarray
    z_l2: float
    w_l2: float
    meta: dict
    rho_common: np.ndarray | None = None

    def __post_init__(self) -> None:
        # a common-rho result (rho (T, s), as files before per-agent rho): rho_common = rho,
        # and rho repeated for every agent
        r = np.asarray(self.rho)
        if r.ndim == 2:
            N = np.asarray(self.x).shape[1]
            if self.rho_common is None:
                self.rho_common = r
            self.rho = np.repeat(r[:, None, :], N, axis=1)
        elif self.rho_common is None:
            raise ValueError(f"rho_common: expected the common rho_bar (T, s) beside a per-agent rho {r.shape}")

    @property
    def gain(self) -> float:
        """||z||_2 / ||w||_2 (nan when w = 0)."""
        return self.z_l2 / self.w_l2 if self.w_l2 > 0 else float("nan")

    def save(self, path: str | Path) -> Path:
        """Write an .npz atomically (temp file + os.replace), byte-identical for identical runs."""
        from lpvctrl.atomic import atomic_output

        path = Path(path)
        arrays = {k: getattr(self, k) for k in RESULT_FIELDS}
        arrays["z_l2"] = np.array(self.z_l2)
        arrays["w_l2"] = np.array(self.w_l2)
        meta = dict(self.meta, fields=RESULT_FIELDS)
        arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
        with atomic_output(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as zf:
            for name, arr in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asanyarray(arr), allow_pickle=False)
                info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
                zf.writestr(info, buf.getvalue())
        return path


def load_run(path: str | Path) -> SimResult:
    """Read a run file written by :meth:`SimResult.save`."""
    with np.load(path, allow_pickle=False) as d:
        meta = json.loads(str(d["meta"]))
        arrays = {k: d[k] for k in RESULT_FIELDS if k in d.files}  # files before rho_common: see SimResult
        return SimResult(**arrays, z_l2=float(d["z_l2"]), w_l2=float(d["w_l2"]), meta=meta)
