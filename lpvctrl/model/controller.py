"""Distributed controllers (12)-(14): evaluation, network matrices (13), versioned JSON files.

A controller has the six gains Ma(rho), Mb(rho), Ba(rho), Ca, Cb, Da, each stored as an affine
coefficient stack (s + 1, p, q): ``G(rho) = G[0] + sum_j rho_j G[1 + j]``.
Per agent i (MATH §1.6):
    x_k,i' = Ma x_k,i + sum_j P_ij Mb x_k,j(t - tau) + Ba y_i
    u_i    = Ca x_k,i + sum_j P_ij Cb x_k,j(t - tau) + Da y_i
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from lpvctrl.atomic import write_json_atomic
from lpvctrl.options import GRAD, CertificateKind, ControllerRho, DelayRate, Mode, OptionError, parse_mismatch
from lpvctrl.model.plantfile import (_integer, _kind, _known_keys, _label, _nested, _numbers, _strings, data_sha256,
                                     plant_from_dict, plant_to_dict, read_capped)

__all__ = ["recorded_coverage", "Controller", "Provenance", "load_controller", "GAIN_KEYS", "CONTROLLER_FORMAT", "content_sha256", "record_note"]

GAIN_KEYS = ("Ma", "Mb", "Ba", "Ca", "Cb", "Da")
CONTROLLER_FORMAT = "lpvctrl-controller/1"
#: the format of lpvctrl.synth.shipped's records (named here for a refusal's hint only; a test keeps the two equal)
SHIPPED_FORMAT = "lpvctrl-certified/1"
#: the keys of a controller file; plant_data / plant_sha256: the full data of the plant it was
#: designed for (canonical plant-file data, lpvctrl.model.plantfile.plant_to_dict) and its sha256
_FILE_KEYS = ("format", "plant", "params", "lower", "upper", "dims", "gamma", "gains", "info",
              "plant_data", "plant_sha256", "content_sha256")
#: info keys a content hash leaves out: the synthesis cache's own hash over the whole entry
_UNHASHED_INFO = ("entry_sha256",)


def content_sha256(data: Mapping[str, Any]) -> str:
    """sha256 over a controller file's data: the gains, gamma, box, embedded plant and the whole
    record in ``info`` (certificate, coverage, gamma claims, options), everything except
    ``content_sha256`` itself and the cache's ``info.entry_sha256``. Written by :meth:`Controller.to_dict`
    and checked on load, so an edited gain, gamma or coverage is refused instead of trusted."""
    d = {k: v for k, v in data.items() if k != "content_sha256"}
    if isinstance(d.get("info"), Mapping):
        d["info"] = {k: v for k, v in d["info"].items() if k not in _UNHASHED_INFO}
    text = json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()
#: the largest controller file read (bytes)
MAX_CONTROLLER_BYTES = 64 * 2**20


def _gain_shapes(n: int, nu: int, ny: int) -> dict[str, tuple[int, int]]:
    return {"Ma": (n, n), "Mb": (n, n), "Ba": (n, ny), "Ca": (nu, n), "Cb": (nu, n), "Da": (nu, ny)}


@dataclass(frozen=True)
class Provenance:
    """Where a controller comes from, typed: what its file's ``info`` records, parsed once.

    source: "synthesis", "published", ... (None: not recorded); mode / grid: where its synthesis
    LMIs were imposed; delay_rate, mismatch, controller_rho: the options it was designed (or,
    after :func:`lpvctrl.app.api.certify_design`, certified) for; certificate_kind: the
    certificate the synthesis ended with; gamma_star: the synthesis optimum; gamma_claimed: the
    synthesis's own gamma (after conditioning); factorization: of I - XY in the recovery;
    conditioning, certificate, coverage: the recorded reports (JSON tables, as written).
    A file's ``info`` is untrusted: a value of the wrong type is a ValueError naming ``info.<key>``.
    The controller file format is unchanged (these are its ``info`` keys); files without them
    (the published gains, older files) read as the defaults.
    """

    source: str | None = None
    mode: Mode = Mode.VERTEX
    grid: int | None = None
    delay_rate: DelayRate = GRAD
    mismatch: tuple[float, ...] | None = None
    controller_rho: ControllerRho = ControllerRho.OWN
    certificate_kind: CertificateKind | None = None
    gamma_star: float | None = None
    gamma_claimed: float | None = None
    factorization: str = "svd"
    conditioning: Mapping[str, Any] | None = None
    certificate: Mapping[str, Any] | None = None
    coverage: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("mode", Mode.parse(self.mode))
        set_("delay_rate", DelayRate.parse(self.delay_rate))
        set_("mismatch", parse_mismatch(self.mismatch))
        set_("controller_rho", ControllerRho.parse(self.controller_rho))
        if self.certificate_kind is not None:
            set_("certificate_kind", CertificateKind.parse(self.certificate_kind, "certificate_kind"))

    def to_info(self) -> dict:
        """The ``info`` entries of a controller file (JSON forms; the reports as given, not
        copied: a synthesis fills its conditioning report after recording it; ``coverage``
        only where there is one). :meth:`from_info` reads them back."""
        d = {"source": self.source, "mode": str(self.mode), "grid": self.grid, "delay_rate": self.delay_rate.to_json(),
             "mismatch": None if self.mismatch is None else list(self.mismatch),
             "controller_rho": str(self.controller_rho),
             "certificate_kind": None if self.certificate_kind is None else str(self.certificate_kind),
             "gamma_star": self.gamma_star, "gamma_claimed": self.gamma_claimed, "factorization": self.factorization,
             "conditioning": self.conditioning, "certificate": self.certificate}
        if self.coverage is not None:
            d["coverage"] = self.coverage
        return d

    @classmethod
    def from_info(cls, info: Mapping[str, Any]) -> "Provenance":
        """Parse a controller's ``info`` (OptionError / ValueError naming ``info.<key>``)."""
        def get(key, parse, default=None):
            v = info.get(key)
            if v is None:
                return default
            try:
                return parse(v)
            except (OptionError, ValueError, TypeError) as exc:
                raise ValueError(f"info.{key}: {exc}") from None

        def number(v):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ValueError(f"expected a finite number, got {v!r}")
            return float(v)

        def table(v):
            if not isinstance(v, Mapping):
                raise ValueError(f"expected a table, got {_kind(v)}")
            return v

        def text(v):
            if not isinstance(v, str):
                raise ValueError(f"expected a string, got {_kind(v)}")
            return v

        def grid(v):
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"expected an integer, got {v!r}")
            return v

        return cls(source=get("source", text), mode=get("mode", Mode.parse, Mode.VERTEX), grid=get("grid", grid),
                   delay_rate=get("delay_rate", DelayRate.from_json, GRAD),
                   mismatch=get("mismatch", parse_mismatch),
                   controller_rho=get("controller_rho", ControllerRho.parse, ControllerRho.OWN),
                   certificate_kind=get("certificate_kind", CertificateKind.parse),
                   gamma_star=get("gamma_star", number), gamma_claimed=get("gamma_claimed", number),
                   factorization=get("factorization", text, "svd"), conditioning=get("conditioning", table),
                   certificate=get("certificate", table), coverage=get("coverage", table))


@dataclass(frozen=True)
class Controller:
    """A full-order distributed LPV controller.

    plant_name: the plant it was designed for; params: scheduling parameter names (s,);
    lower, upper: (s,) the box it is valid on; gains: mapping GAIN_KEYS -> (s + 1, p, q);
    gamma: the certified (or claimed) L2 gain bound, None if unknown; info: free metadata
    (solver, times, options, certificate report); plant_data: the full data of the plant it was
    designed for (:func:`lpvctrl.model.plantfile.plant_to_dict`, set by :meth:`with_plant`), None
    for controllers that do not carry it (the published gains, old files).
    """

    plant_name: str
    params: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    gains: Mapping[str, np.ndarray]
    gamma: float | None = None
    info: Mapping[str, Any] = field(default_factory=dict)
    plant_data: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.gamma is not None:
            g = self.gamma
            if isinstance(g, bool) or not isinstance(g, (int, float, np.floating, np.integer)) \
                    or not np.isfinite(g) or g <= 0:
                raise ValueError(f"controller.gamma: expected a positive finite L2-gain bound or null, got {g!r}")
        if self.plant_data is not None:
            if not isinstance(self.plant_data, Mapping):
                raise ValueError(f"controller.plant_data: expected a table of plant data, got {_kind(self.plant_data)}")
            object.__setattr__(self, "plant_data", json.loads(json.dumps(self.plant_data)))
        params = tuple(self.params)
        s = len(params)
        lo = np.asarray(self.lower, dtype=float).reshape(-1)
        hi = np.asarray(self.upper, dtype=float).reshape(-1)
        if lo.shape != (s,) or hi.shape != (s,):
            raise ValueError(f"controller.lower/upper: expected shape ({s},), got {lo.shape}, {hi.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"controller.lower/upper: expected finite bounds, got {lo.tolist()}, {hi.tolist()}")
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

    def __reduce__(self):
        # pickled through the constructor (its read-only mappings do not pickle; the checks run again)
        return (_controller_from_fields, (self.plant_name, self.params, self.lower, self.upper, dict(self.gains),
                                          self.gamma, dict(self.info), self.plant_data))

    n = property(lambda self: self.gains["Ma"].shape[1])
    nu = property(lambda self: self.gains["Ca"].shape[1])
    ny = property(lambda self: self.gains["Ba"].shape[2])
    s = property(lambda self: len(self.params))

    @property
    def provenance(self) -> Provenance:
        """What :attr:`info` records about this controller's making, typed (:class:`Provenance`)."""
        return Provenance.from_info(self.info)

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

    @property
    def plant_sha256(self) -> str | None:
        """sha256 of the embedded plant data (None when the controller carries none)."""
        return None if self.plant_data is None else data_sha256(self.plant_data)

    def with_plant(self, plant) -> "Controller":
        """This controller carrying the full data of ``plant`` (checked to fit), so that a
        certificate of its file is checked against that plant and no other."""
        import dataclasses

        self.check_plant(plant)
        return dataclasses.replace(self, plant_name=plant.name, plant_data=plant_to_dict(plant))

    def embedded_plant(self):
        """The Plant this controller carries (ValueError if it carries none)."""
        if self.plant_data is None:
            raise ValueError(f"controller for {self.plant_name!r}: carries no plant data")
        return plant_from_dict(dict(self.plant_data), source="controller.plant_data")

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
        """The file data, with ``content_sha256`` over all of it (:func:`content_sha256`)."""
        d = self._data()
        d["content_sha256"] = content_sha256(d)
        return d

    def _data(self) -> dict:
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
        } | ({} if self.plant_data is None else {"plant_data": self.plant_data, "plant_sha256": self.plant_sha256})

    def save(self, path: str | Path) -> Path:
        """Write the controller as versioned JSON, atomically (temp file + rename)."""
        return write_json_atomic(self.to_dict(), path)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "<dict>") -> "Controller":
        """A controller from file data; every field's type is checked and unknown keys are refused
        (ValueError "controller file SOURCE: FIELD: expected ..., got ...")."""
        try:
            return cls._from_dict(d)
        except ValueError as exc:
            raise ValueError(f"controller file {source}: {exc}") from None

    @classmethod
    def _from_dict(cls, d) -> "Controller":
        if not isinstance(d, Mapping) or d.get("format") != CONTROLLER_FORMAT:
            got = d.get("format") if isinstance(d, Mapping) else type(d).__name__
            hint = (" (a shipped certified record of a robot's physical plant: the robots read it themselves, "
                    "python -m sim.closedloop ROBOT; lpvctrl synth PLANT_FILE --out F.json writes a controller file)"
                    if got == SHIPPED_FORMAT else "")
            raise ValueError(f"format: expected {CONTROLLER_FORMAT!r}, got {got!r}{hint}")
        _known_keys(d, _FILE_KEYS, "")
        for k in ("plant", "params", "lower", "upper", "gains"):
            if k not in d:
                raise ValueError(f"{k}: missing field")
        if not isinstance(d["plant"], str):
            raise ValueError(f"plant: expected the plant's name (a string), got {_kind(d['plant'])}")
        _label(d["plant"], "plant")  # printable, at most 200 characters: it reaches logs and titles
        params = [_label(v, f"params[{i}]") for i, v in enumerate(_strings(d["params"], "params"))]
        s = len(params)
        lower, upper = (_numbers(d[k], k, s) for k in ("lower", "upper"))
        gamma = d.get("gamma")
        if gamma is not None and (isinstance(gamma, bool) or not isinstance(gamma, (int, float))):
            raise ValueError(f"gamma: expected a positive number or null, got {_kind(gamma)}")
        gains = d["gains"]
        if not isinstance(gains, Mapping):
            raise ValueError(f"gains: expected a table of the gains {list(GAIN_KEYS)}, got {_kind(gains)}")
        _known_keys(gains, GAIN_KEYS, "gains")
        for k in GAIN_KEYS:
            if k not in gains:
                raise ValueError(f"gains.{k}: missing")
        arrays = {k: _nested(gains[k], f"gains.{k}", 3) for k in GAIN_KEYS}
        info = d.get("info", {})
        if not isinstance(info, Mapping):
            raise ValueError(f"info: expected a table, got {_kind(info)}")
        if "dims" in d:
            dims = d["dims"]
            if not isinstance(dims, Mapping):
                raise ValueError(f"dims: expected a table with n, nu, ny, got {_kind(dims)}")
            _known_keys(dims, ("n", "nu", "ny"), "dims")
            have = {"n": arrays["Ma"].shape[-1], "nu": arrays["Ca"].shape[-2], "ny": arrays["Ba"].shape[-1]}
            for k in have:
                if k not in dims:
                    raise ValueError(f"dims.{k}: missing")
            for k, v in dims.items():
                if _integer(v, f"dims.{k}", 1, 10**6) != have[k]:
                    raise ValueError(f"dims.{k}: expected {have[k]} (the gains' shape), got {v}")
        plant_data = d.get("plant_data")
        if ("plant_data" in d) != ("plant_sha256" in d):
            raise ValueError("plant_data, plant_sha256: expected both or neither, got one")
        if plant_data is not None:
            if not isinstance(plant_data, Mapping):
                raise ValueError(f"plant_data: expected a table of plant data, got {_kind(plant_data)}")
            try:
                real = data_sha256(plant_data)
            except ValueError as exc:  # NaN or inf inside
                raise ValueError(f"plant_data: not canonical plant data ({exc})") from None
            if d["plant_sha256"] != real:
                raise ValueError(f"plant_sha256: expected the sha256 of plant_data ({real[:16]}...), got "
                                 f"{str(d['plant_sha256'])[:16]!r}...: the file was edited after it was written")
        ctrl = cls(plant_name=d["plant"], params=tuple(params), lower=lower, upper=upper, gains=arrays,
                   gamma=gamma, info=info, plant_data=plant_data)
        if plant_data is not None:
            ctrl.check_plant(ctrl.embedded_plant())
        # last, so that a malformed field is named first: the gains and the record as written
        if "content_sha256" in d:
            real = content_sha256(d)
            if d["content_sha256"] != real:
                raise ValueError(f"content_sha256: expected the sha256 of the file's gains and record "
                                 f"({real[:16]}...), got {str(d['content_sha256'])[:16]!r}...: the file was edited "
                                 "after it was written (gains, gamma, certificate or coverage); synthesise it again")
            ctrl._set_record("recorded, not re-checked (controller file; its content hash matches)")
        else:
            ctrl._set_record("recorded, not re-checked (controller file without a content hash: written by "
                             "hand or by an older version)")
        return ctrl

    def _set_record(self, note: str) -> "Controller":
        """Say where this controller's record (certificate, coverage, gamma) comes from and
        whether it was re-checked (:func:`record_note`); not copied by ``dataclasses.replace``."""
        object.__setattr__(self, "_record_note", str(note))
        return self


def recorded_coverage(ctrl) -> dict | None:
    """The coverage record (a :class:`lpvctrl.certify.certificate.Coverage` as a dict, not yet
    checked) of ``ctrl``'s passed certificate: the certificate's own, else the controller's info;
    None when no passed certificate or no record."""
    info = dict(getattr(ctrl, "info", {}) or {})
    cert = info.get("certificate")
    if not (isinstance(cert, Mapping) and cert.get("passed") is True):
        return None
    raw = cert.get("coverage") or info.get("coverage")
    return dict(raw) if isinstance(raw, Mapping) else None


def record_note(ctrl) -> str:
    """Where ``ctrl``'s recorded certificate comes from, for every print of it as certified: a
    controller read from a file says "recorded, not re-checked (...)"; one made in this process
    (synthesised and certified, or certified after loading) "certified in this run"."""
    cert = dict(getattr(ctrl, "info", {}) or {}).get("certificate")
    if not (isinstance(cert, Mapping) and cert.get("passed") is True):
        return "not certified (no passed certificate recorded)"
    note = getattr(ctrl, "_record_note", None)
    return note if note else "certified in this run"


def load_controller(path: str | Path) -> Controller:
    """Load a controller saved by :meth:`Controller.save`; clear errors for missing/corrupt files."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"controller file {path}: does not exist")
    raw = read_capped(path, "controller file", MAX_CONTROLLER_BYTES)
    try:
        data = json.loads(raw.decode("utf-8-sig"))  # a leading byte-order mark is accepted
    except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError, Python's int-digits limit
        raise ValueError(f"controller file {path}: not valid JSON ({str(exc)[:200]})") from None
    except RecursionError:
        raise ValueError(f"controller file {path}: not valid JSON (nested too deeply)") from None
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
    if hasattr(obj, "to_json") and not isinstance(obj, type):  # an option type (lpvctrl.options)
        return _jsonable(obj.to_json())
    if isinstance(obj, str):  # the option enums are str: written as their plain string
        return str(obj)
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    return obj


def _controller_from_fields(plant_name, params, lower, upper, gains, gamma, info, plant_data) -> Controller:
    """Controller.__reduce__'s constructor (module level, so that pickle finds it by name)."""
    return Controller(plant_name, params, lower, upper, gains, gamma, info, plant_data)
