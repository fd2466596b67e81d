"""Distributed controllers (12)-(14): evaluation, network matrices (13), versioned JSON files.

A controller has the six gains Ma(rho), Mb(rho), Ba(rho), Ca, Cb, Da, each stored as an affine
coefficient stack (s + 1, p, q): ``G(rho) = G[0] + sum_j rho_j G[1 + j]``.
Per agent i (MATH §1.6):
    x_k,i' = Ma x_k,i + sum_j P_ij Mb x_k,j(t - tau) + Ba y_i
    u_i    = Ca x_k,i + sum_j P_ij Cb x_k,j(t - tau) + Da y_i
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from lpvctrl.atomic import write_json_atomic

__all__ = ["Controller", "load_controller", "GAIN_KEYS", "CONTROLLER_FORMAT"]

GAIN_KEYS = ("Ma", "Mb", "Ba", "Ca", "Cb", "Da")
CONTROLLER_FORMAT = "lpvctrl-controller/1"


def _gain_shapes(n: int, nu: int, ny: int) -> dict[str, tuple[int, int]]:
    return {"Ma": (n, n), "Mb": (n, n), "Ba": (n, ny), "Ca": (nu, n), "Cb": (nu, n), "Da": (nu, ny)}


@dataclass(frozen=True)
class Controller:
    """A full-order distributed LPV controller.

    plant_name: the plant it was designed for; params: scheduling parameter names (s,);
    lower, upper: (s,) the box it is valid on; gains: mapping GAIN_KEYS -> (s + 1, p, q);
    gamma: the certified (or claimed) L2 gain bound, None if unknown; info: free metadata
    (solver, times, options, certificate report).
    """

    plant_name: str
    params: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    gains: Mapping[str, np.ndarray]
    gamma: float | None = None
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        params = tuple(self.params)
        s = len(params)
        lo = np.asarray(self.lower, dtype=float).reshape(-1)
        hi = np.asarray(self.upper, dtype=float).reshape(-1)
        if lo.shape != (s,) or hi.shape != (s,):
            raise ValueError(f"controller.lower/upper: expected shape ({s},), got {lo.shape}, {hi.shape}")
        missing = set(GAIN_KEYS) - set(self.gains)
        if missing:
            raise ValueError(f"controller.gains: missing {sorted(missing)}")
        Ma = np.asarray(self.gains["Ma"], dtype=float)
        Ca = np.asarray(self.gains["Ca"], dtype=float)
        Ba = np.asarray(self.gains["Ba"], dtype=float)
        if Ma.ndim != 3:
            raise ValueError(f"controller.gains.Ma: expected (s + 1, n, n), got shape {Ma.shape}")
        n, nu, ny = Ma.shape[1], Ca.shape[-2], Ba.shape[-1]
        g = {}
        for k, (p, q) in _gain_shapes(n, nu, ny).items():
            arr = np.asarray(self.gains[k], dtype=float)
            if arr.shape != (s + 1, p, q):
                raise ValueError(f"controller.gains.{k}: expected shape {(s + 1, p, q)}, got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"controller.gains.{k}: expected finite entries, got NaN or inf")
            arr = arr.copy()
            arr.setflags(write=False)
            g[k] = arr
        object.__setattr__(self, "params", params)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)
        object.__setattr__(self, "gains", MappingProxyType(g))
        object.__setattr__(self, "gamma", None if self.gamma is None else float(self.gamma))
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))

    n = property(lambda self: self.gains["Ma"].shape[1])
    nu = property(lambda self: self.gains["Ca"].shape[1])
    ny = property(lambda self: self.gains["Ba"].shape[2])
    s = property(lambda self: len(self.params))

    def at(self, rho) -> dict[str, np.ndarray]:
        """The six gains at rho (s,): {"Ma": (n, n), "Mb": (n, n), "Ba": (n, ny), "Ca": (nu, n), "Cb": (nu, n), "Da": (nu, ny)}."""
        r = np.asarray(rho, dtype=float).reshape(-1)
        if r.shape != (self.s,):
            raise ValueError(f"rho: expected shape ({self.s},) for parameters {list(self.params)}, got {np.shape(rho)}")
        return {k: c[0] + np.tensordot(r, c[1:], axes=1) for k, c in self.gains.items()}

    def at_many(self, rhos) -> dict[str, np.ndarray]:
        """Gains at many parameter values: rhos (K, s) -> each gain (K, p, q)."""
        R = np.atleast_2d(np.asarray(rhos, dtype=float))
        return {k: c[0][None] + np.einsum("kj,jpq->kpq", R, c[1:]) for k, c in self.gains.items()}

    def network_matrices(self, P: np.ndarray, rho) -> dict[str, np.ndarray]:
        """The network controller (13) for a pattern matrix P (N, N) at rho.

        Returns "Ak" = I (x) Ma, "Akd" = P (x) Mb, "Bk" = I (x) Ba, "Ck" = I (x) Ca,
        "Ckd" = P (x) Cb, "Dk" = I (x) Da, so that
        x_k' = Ak x_k + Akd x_k(t - tau) + Bk y and u = Ck x_k + Ckd x_k(t - tau) + Dk y.
        """
        g = self.at(rho)
        P = np.asarray(P, dtype=float)
        if P.ndim != 2 or P.shape[0] != P.shape[1]:
            raise ValueError(f"P: expected a square (N, N) pattern matrix, got shape {P.shape}")
        eye = np.eye(P.shape[0])
        return {
            "Ak": np.kron(eye, g["Ma"]), "Akd": np.kron(P, g["Mb"]), "Bk": np.kron(eye, g["Ba"]),
            "Ck": np.kron(eye, g["Ca"]), "Ckd": np.kron(P, g["Cb"]), "Dk": np.kron(eye, g["Da"]),
        }

    def max_gain(self) -> float:
        """Largest |entry| of any gain over the vertices of the box."""
        from itertools import product

        verts = np.array(list(product(*zip(self.lower, self.upper))))
        return float(max(np.max(np.abs(v)) for v in self.at_many(verts).values()))

    def to_control(self, rho, *, name: str | None = None):
        """The frozen local controller of one agent at rho as a ``control.StateSpace``.

        States xk[0..n-1]; inputs y[0..ny-1] (the agent's measurement) and nbr[0..n-1], the
        delayed neighbour combination sum_j P_ij x_k,j(t - tau); outputs u[0..nu-1]:
            xk' = Ma xk + Mb nbr + Ba y ,   u = Ca xk + Cb nbr + Da y .
        Needs the optional extra ``control`` (pip install lpvctrl[control])."""
        ct = _import_control()
        g = self.at(rho)
        n, nu, ny = self.n, self.nu, self.ny
        B = np.hstack([g["Ba"], g["Mb"]])
        D = np.hstack([g["Da"], g["Cb"]])
        return ct.ss(g["Ma"], B, g["Ca"], D, name=name or f"{self.plant_name} controller",
                     states=[f"xk[{i}]" for i in range(n)],
                     inputs=[f"y[{i}]" for i in range(ny)] + [f"nbr[{i}]" for i in range(n)],
                     outputs=[f"u[{i}]" for i in range(nu)])

    def check_plant(self, plant) -> None:
        """Raise ValueError if this controller does not fit ``plant`` (dimensions or parameter names)."""
        want = {"n": plant.n, "nu": plant.nu, "ny": plant.ny}
        have = {"n": self.n, "nu": self.nu, "ny": self.ny}
        if want != have or tuple(self.params) != tuple(plant.params):
            raise ValueError(
                f"controller: designed for plant {self.plant_name!r} with dims {have} and parameters "
                f"{list(self.params)}; the plant {plant.name!r} has dims {want} and parameters {list(plant.params)}"
            )

    # files -------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "format": CONTROLLER_FORMAT,
            "plant": self.plant_name,
            "params": list(self.params),
            "lower": self.lower.tolist(),
            "upper": self.upper.tolist(),
            "dims": {"n": self.n, "nu": self.nu, "ny": self.ny},
            "gamma": self.gamma,
            "gains": {k: v.tolist() for k, v in self.gains.items()},
            "info": _jsonable(dict(self.info)),
        }

    def save(self, path: str | Path) -> Path:
        """Write the controller as versioned JSON, atomically (temp file + rename)."""
        return write_json_atomic(self.to_dict(), path)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "<dict>") -> "Controller":
        if not isinstance(d, Mapping) or d.get("format") != CONTROLLER_FORMAT:
            got = d.get("format") if isinstance(d, Mapping) else type(d).__name__
            raise ValueError(f"controller file {source}: format: expected {CONTROLLER_FORMAT!r}, got {got!r}")
        try:
            return cls(
                plant_name=d["plant"], params=tuple(d["params"]), lower=d["lower"], upper=d["upper"],
                gains={k: np.asarray(v, dtype=float) for k, v in d["gains"].items()},
                gamma=d.get("gamma"), info=d.get("info", {}),
            )
        except KeyError as exc:
            raise ValueError(f"controller file {source}: missing field {exc.args[0]!r}") from exc


def load_controller(path: str | Path) -> Controller:
    """Load a controller saved by :meth:`Controller.save`; clear errors for missing/corrupt files."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"controller file {path}: does not exist")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"controller file {path}: not valid JSON ({exc})") from exc
    return Controller.from_dict(data, source=str(path))


def _import_control():
    """python-control, or a clear error naming the optional extra."""
    try:
        import control
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("to_control needs python-control: pip install 'lpvctrl[control]' "
                          "(or pip install control==0.10.2)") from exc
    return control


def _jsonable(obj):
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    return obj
