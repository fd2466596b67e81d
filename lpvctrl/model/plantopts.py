"""What a plant file may say besides its dynamics: its scheduling signal and its design options.

Two optional tables of a plant file (``docs/plant-file.md``):

``[schedule]`` -- the default scheduling signal rho(t) and the switching period of the runs
(``lpvctrl simulate``, netsim campaign specs; the physics takes its switch period), as a
:class:`ScheduleSpec`::

    [schedule]
    kind = "sine"            # constant | sine | ramp | random | samples
    offset = [0.0, 0.0]      # kind-specific keys, one entry per scheduling parameter
    amplitude = [5.0, 1.0]
    omega = [1.0, 5.0]       # rad/s
    shape = ["sin", "abs_cos"]
    switch_period = 0.1      # s: the paper's switching (46)/(52) is redrawn this often

A plant without one runs :func:`default_schedule_spec`: every parameter swept through its whole
box by a sine around the box's centre, as fast as its rate bound allows but at most 1 rad/s, and
a switch period of 1 s.

``[design]`` -- the options its controller is designed and certified with, as a
:class:`DesignOptions` (the defaults of ``lpvctrl synth FILE`` and of a robot's physical
controller; command-line flags override them)::

    [design]
    delay_rate = "any"       # "grad" | "any" | a bound d in [0, 1) on |tau_dot|
    mismatch = [0.03]        # delta_bar per parameter (MATH 9.3), certified on the whole box
    controller_rho = "common"  # "own" | "common"
    hold_period = 0.01       # s: the controllers' zero-order hold (stored; see DesignOptions)
    model_error = {size = 0.05, on = "state", rows = [2, 3], how = "measured by sim.fidelity over the envelope"}

Both are parsed strictly (unknown keys refused with the nearest name, every number checked
against the box and its rate bounds) and are not part of the plant's dynamics: neither enters
:func:`lpvctrl.model.plantfile.plant_to_dict` nor the plant's sha256.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lpvctrl.options import GRAD, ControllerRho, DelayRate

__all__ = ["ScheduleSpec", "DesignOptions", "ModelError", "SCHEDULE_KINDS", "SINE_SHAPES",
           "DEFAULT_SWITCH_PERIOD_S",
           "parse_schedule", "parse_design", "default_schedule_spec", "schedule_spec_for"]

SCHEDULE_KINDS = ("constant", "sine", "ramp", "random", "samples")
#: wave forms of a "sine" schedule: rho_j = offset_j + amplitude_j * shape(omega_j t + phase_j)
SINE_SHAPES = ("sin", "cos", "abs_sin", "abs_cos", "sin2")
#: the switch period of a plant file that gives none, s
DEFAULT_SWITCH_PERIOD_S = 1.0
#: keys per kind (besides "kind" and "switch_period")
_KIND_KEYS = {
    "constant": ("value",),
    "sine": ("offset", "amplitude", "omega", "phase", "shape"),
    "ramp": ("start", "end", "duration"),
    "random": ("seed", "period", "horizon", "rate_fraction"),
    "samples": ("file", "t", "values"),
}
_DESIGN_KEYS = ("delay_rate", "mismatch", "controller_rho", "hold_period", "hold_iter", "model_error")
MAX_SAMPLES = 10**6
_TOL = 1e-9


def _known(table: dict, known, field: str) -> None:
    import difflib

    for key in table:
        if key not in known:
            near = difflib.get_close_matches(str(key), list(known), n=1, cutoff=0.5)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ValueError(f"{field}.{key}: unknown key{hint} (expected one of {list(known)})")


def _num(v, field: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{field}: expected a finite number, got {v!r}")
    return float(v)


def _vec(v, field: str, s: int) -> np.ndarray:
    """s numbers (a bare number is taken for every parameter)."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        v = [v] * s
    if not isinstance(v, list) or len(v) != s:
        raise ValueError(f"{field}: expected {s} numbers (one per scheduling parameter), got {v!r}")
    return np.array([_num(x, f"{field}[{i}]") for i, x in enumerate(v)])


@dataclass(frozen=True)
class ScheduleSpec:
    """A scheduling signal as data. kind: one of :data:`SCHEDULE_KINDS`; params: its keys as
    plain tuples of floats / strings (see the module docstring); switch_period: s;
    description: one line. Built into an ``lpvctrl.netsim.signals.Schedule`` by
    :func:`lpvctrl.netsim.signals.schedule_from_spec`."""

    kind: str
    params: tuple[tuple[str, object], ...]
    switch_period: float = DEFAULT_SWITCH_PERIOD_S
    description: str = ""
    declared: bool = True  # False: the default derived from the box (no [schedule] in the file)

    def get(self, key: str):
        return dict(self.params)[key]


@dataclass(frozen=True)
class ModelError:
    """A norm-bounded model error per agent (:mod:`lpvctrl.lmi.hold`, MATH §9.3's S-procedure): |p_i| <= size |q_i|.

    on: "state" (q_i = (x_i, u_i), p_i enters the plant state rows ``rows``; None: every row) or
    "input" (q_i = u_i, p_i is added to u_i: it enters through B2); how: how the size was
    obtained (recorded in the coverage: a measured size is a measurement, not a proof); region:
    the state region the size was measured over, as (name, bound) pairs on |quantity| (names the
    robot's monitor knows; lpvctrl only carries them), or None; residual: the part of the measured
    departure that is not proportional to q (state units per second, at q = 0): not covered by
    the channel, recorded so that a run can list it with its size."""

    size: float
    on: str = "state"
    rows: tuple | None = None
    how: str = ""
    region: tuple | None = None
    residual: float = 0.0

    def to_dict(self) -> dict:
        return {"size": float(self.size), "on": self.on, "rows": None if self.rows is None else list(self.rows),
                "how": self.how, "region": None if self.region is None else dict(self.region),
                "residual": float(self.residual)}

    @classmethod
    def from_any(cls, v, field: str = "model_error") -> "ModelError | None":
        """None, a ModelError or its dict (keys size, on, rows, how), checked (ValueError naming the field)."""
        if v is None or isinstance(v, cls):
            return v
        if not isinstance(v, dict):
            raise ValueError(f"{field}: expected a table {{size = eps, on = 'state'|'input', how = '...'}}, got {v!r}")
        extra = set(v) - {"size", "on", "rows", "how", "region", "residual"}
        if extra:
            raise ValueError(f"{field}.{sorted(extra)[0]}: unknown key (expected size, on, rows, how, region, residual)")
        if "size" not in v:
            raise ValueError(f"{field}.size: missing (the bound eps on |p_i| / |q_i|)")
        size = v["size"]
        if isinstance(size, bool) or not isinstance(size, (int, float)) or not np.isfinite(size) or size < 0:
            raise ValueError(f"{field}.size: expected a finite number >= 0, got {size!r}")
        on = v.get("on", "state")
        if on not in ("state", "input"):
            raise ValueError(f"{field}.on: expected 'state' or 'input', got {on!r}")
        rows = v.get("rows")
        if rows is not None:
            if (not isinstance(rows, (list, tuple)) or not rows
                    or any(isinstance(r, bool) or not isinstance(r, int) or r < 0 for r in rows)
                    or len(set(rows)) != len(rows)):
                raise ValueError(f"{field}.rows: expected distinct state indices >= 0, got {rows!r}")
            if on != "state":
                raise ValueError(f"{field}.rows: only with on = 'state' (an input error enters through B2)")
            rows = tuple(int(r) for r in rows)
        how = v.get("how", "")
        if not isinstance(how, str):
            raise ValueError(f"{field}.how: expected a string (how the size was obtained), got {how!r}")
        region = v.get("region")
        if region is not None:
            if not isinstance(region, dict) or not region:
                raise ValueError(f"{field}.region: expected a table of bounds {{name = bound}}, got {region!r}")
            for k, b in region.items():
                if (isinstance(b, bool) or not isinstance(b, (int, float)) or not math.isfinite(b) or b <= 0):
                    raise ValueError(f"{field}.region.{k}: expected a finite bound > 0, got {b!r}")
            region = tuple((str(k), float(b)) for k, b in region.items())
        res = v.get("residual", 0.0)
        if isinstance(res, bool) or not isinstance(res, (int, float)) or not math.isfinite(res) or res < 0:
            raise ValueError(f"{field}.residual: expected a finite number >= 0, got {res!r}")
        return cls(float(size), on, rows, how, region, float(res))


@dataclass(frozen=True)
class DesignOptions:
    """The design options a plant file declares (``[design]``).

    delay_rate: a :class:`lpvctrl.options.DelayRate` (grad | any | d in [0, 1)); mismatch:
    delta_bar (s,) or None; controller_rho: a :class:`lpvctrl.options.ControllerRho` (strings
    are parsed); hold_period: the controllers' zero-order hold of u, s, or None: the
    synthesis and its certificate cover it (:func:`lpvctrl.synth.synthesize`'s ``hold``; with a
    mismatch, as plant-side channels of the held-loop certificate, controllers on the common rho);
    hold_iter: V-K rounds on the held loop. model_error: a norm-bounded model error per agent
    (:class:`lpvctrl.lmi.hold.ModelError`: size, on "state" | "input", rows, how) that the held-loop
    certificate covers (needs hold_period), or None. declared: the keys the file gave (the others
    are these defaults)."""

    delay_rate: DelayRate = GRAD
    mismatch: tuple[float, ...] | None = None
    controller_rho: ControllerRho = ControllerRho.OWN
    hold_period: float | None = None
    hold_iter: int = 0
    model_error: object = None
    declared: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "delay_rate", DelayRate.parse(self.delay_rate, "design.delay_rate"))
        object.__setattr__(self, "controller_rho", ControllerRho.parse(self.controller_rho, "design.controller_rho"))

    def synthesis_options(self) -> dict:
        """Keywords of :func:`lpvctrl.synth.synthesize` that shape the synthesis (delay rate, hold),
        in their JSON forms (they key the synthesis cache and the physical certificate's file)."""
        opts: dict = {"delay_rate": self.delay_rate.to_json()}
        if self.hold_period is not None:
            opts.update(hold=self.hold_period, hold_iter=self.hold_iter)
            if self.mismatch is not None and any(self.mismatch):
                opts["hold_mismatch"] = list(self.mismatch)
        return opts

    def certificate_options(self) -> dict:
        """What the certificate must cover besides the synthesis (mismatch, controller rho; with a
        hold the held-loop certificate covers the mismatch itself)."""
        out: dict = {}
        if self.model_error is not None:  # certified after the synthesis, with the hold and any mismatch
            out["model_error"] = self.model_error.to_dict()
            if self.mismatch is not None and any(self.mismatch):
                out.update(mismatch=list(self.mismatch), controller_rho=str(self.controller_rho))
        if self.mismatch is None or not any(self.mismatch) or self.hold_period is not None:
            return out
        return {"mismatch": list(self.mismatch), "controller_rho": str(self.controller_rho)}

    def to_dict(self) -> dict:
        return {"delay_rate": self.delay_rate.to_json(), "mismatch": None if self.mismatch is None else list(self.mismatch),
                "controller_rho": self.controller_rho, "hold_period": self.hold_period, "hold_iter": self.hold_iter,
                "model_error": None if self.model_error is None else self.model_error.to_dict()}


def parse_design(table, box, n: int | None = None) -> DesignOptions:
    """The ``[design]`` table of a plant file (ValueError naming the field otherwise)."""
    if not isinstance(table, dict):
        raise ValueError(f"design: expected a table [design], got {type(table).__name__}")
    _known(table, _DESIGN_KEYS, "design")
    kw: dict = {}
    if "delay_rate" in table:
        kw["delay_rate"] = DelayRate.parse(table["delay_rate"], "design.delay_rate")
    if "mismatch" in table:
        m = _vec(table["mismatch"], "design.mismatch", box.s)
        if np.any(m < 0):
            raise ValueError(f"design.mismatch: expected bounds >= 0, got {m.tolist()}")
        kw["mismatch"] = tuple(float(x) for x in m)
    if "controller_rho" in table:
        c = ControllerRho.parse(table["controller_rho"], "design.controller_rho")
        if "mismatch" not in table:
            raise ValueError("design.controller_rho: only meaningful with design.mismatch (which rho the "
                             "controllers run on when each agent has its own)")
        kw["controller_rho"] = c
    if "hold_period" in table:
        h = _num(table["hold_period"], "design.hold_period")
        if not h > 0:
            raise ValueError(f"design.hold_period: expected a positive period in seconds, got {h}")
        kw["hold_period"] = h
        if "mismatch" in table and kw.get("controller_rho", ControllerRho.OWN) != ControllerRho.COMMON:
            raise ValueError("design.controller_rho: with design.hold_period the mismatch is certified as plant-side "
                             "channels (controllers on the common rho): expected 'common', got "
                             f"{kw.get('controller_rho', 'own')!r}")
    if "hold_iter" in table:
        it = table["hold_iter"]
        if isinstance(it, bool) or not isinstance(it, int) or not 0 <= it <= 50:
            raise ValueError(f"design.hold_iter: expected an integer in [0, 50] (V-K rounds), got {it!r}")
        if "hold_period" not in table:
            raise ValueError("design.hold_iter: only meaningful with design.hold_period")
        kw["hold_iter"] = it
    if "model_error" in table:
        me = ModelError.from_any(table["model_error"], "design.model_error")
        if "hold_period" not in table:
            raise ValueError("design.model_error: only with design.hold_period (the held-loop certificate covers it)")
        if n is not None and me.rows is not None and max(me.rows) >= n:
            raise ValueError(f"design.model_error.rows: expected state indices < n = {n}, got {list(me.rows)}")
        kw["model_error"] = me
    return DesignOptions(declared=tuple(k for k in _DESIGN_KEYS if k in table), **kw)


# ----------------------------------------------------------------------------- schedules
def sine_range_and_rate(offset, amplitude, omega, shape) -> tuple[float, float, float]:
    """(min, max, sup |d/dt|) of offset + amplitude * shape(omega t + phase) over all t."""
    a, w = float(amplitude), abs(float(omega))
    if shape in ("sin", "cos"):
        lo, hi = offset - abs(a), offset + abs(a)
    else:  # abs_sin, abs_cos, sin2 range over [0, 1] before scaling
        lo, hi = min(offset, offset + a), max(offset, offset + a)
    if w == 0:  # constant at its value at t = 0, which the caller evaluates; keep the full range
        return lo, hi, 0.0
    return lo, hi, abs(a) * w


def _check_in_box(field: str, lo, hi, box) -> None:
    for j, nm in enumerate(box.names):
        if lo[j] < box.lower[j] - _TOL or hi[j] > box.upper[j] + _TOL:
            raise ValueError(f"{field}: parameter {nm!r} would range over [{lo[j]:.6g}, {hi[j]:.6g}], outside "
                             f"the box [{box.lower[j]:g}, {box.upper[j]:g}] (parameters.lower/upper)")


def _check_rate(field: str, rate, box) -> None:
    for j, nm in enumerate(box.names):
        if rate[j] > box.rate[j] * (1 + _TOL) + _TOL:
            raise ValueError(f"{field}: parameter {nm!r} would change at up to {rate[j]:.6g} per s, above its "
                             f"rate bound {box.rate[j]:g} (parameters.rate)")


def _samples_from_file(path: Path, s: int, reader) -> tuple[np.ndarray, np.ndarray]:
    if reader is None:
        raise ValueError(f"schedule.file {path}: no file reader given")
    raw = reader(path)
    try:
        rows = [ln for ln in raw.decode("utf-8").splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        data = np.array([[float(x) for x in ln.replace(",", " ").split()] for ln in rows], dtype=float)
    except (UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"schedule.file {path}: expected rows 't, rho_1, ..., rho_s' of numbers ({exc})") from None
    if data.ndim != 2 or data.shape[1] != s + 1:
        raise ValueError(f"schedule.file {path}: expected {s + 1} columns (t and one per parameter), "
                         f"got {data.shape[1] if data.ndim == 2 else 'ragged rows'}")
    return data[:, 0], data[:, 1:]


def parse_schedule(table, box, base_dir: Path | None = None, reader=None) -> ScheduleSpec:
    """The ``[schedule]`` table of a plant file, validated against the box and its rate bounds.

    base_dir: the folder a samples ``file`` is relative to; reader(path) -> bytes: how it is read
    (:func:`lpvctrl.model.plantfile.read_samples`, size-capped)."""
    if not isinstance(table, dict):
        raise ValueError(f"schedule: expected a table [schedule], got {type(table).__name__}")
    kind = table.get("kind")
    if kind not in SCHEDULE_KINDS:
        raise ValueError(f"schedule.kind: expected one of {list(SCHEDULE_KINDS)}, got {kind!r}")
    _known(table, ("kind", "switch_period", *_KIND_KEYS[kind]), "schedule")
    per = DEFAULT_SWITCH_PERIOD_S
    if "switch_period" in table:
        per = _num(table["switch_period"], "schedule.switch_period")
        if not per > 0:
            raise ValueError(f"schedule.switch_period: expected a positive period in seconds, got {per}")
    s = box.s
    center = 0.5 * (box.lower + box.upper)
    f = "schedule"
    if kind == "constant":
        v = _vec(table["value"], f"{f}.value", s) if "value" in table else center
        _check_in_box(f"{f}.value", v, v, box)
        params = (("value", tuple(v.tolist())),)
        desc = f"constant {v.tolist()}"
    elif kind == "sine":
        for k in ("offset", "amplitude", "omega"):
            if k not in table:
                raise ValueError(f"{f}.{k}: missing (a sine needs offset, amplitude and omega; phase, shape optional)")
        off, amp = _vec(table["offset"], f"{f}.offset", s), _vec(table["amplitude"], f"{f}.amplitude", s)
        om = _vec(table["omega"], f"{f}.omega", s)
        ph = _vec(table.get("phase", 0.0), f"{f}.phase", s)
        shp = table.get("shape", "sin")
        shp = [shp] * s if isinstance(shp, str) else shp
        if not isinstance(shp, list) or len(shp) != s or any(x not in SINE_SHAPES for x in shp):
            raise ValueError(f"{f}.shape: expected one of {list(SINE_SHAPES)} per parameter ({s}), got {shp!r}")
        lo, hi, rt = np.zeros(s), np.zeros(s), np.zeros(s)
        for j in range(s):
            lo[j], hi[j], rt[j] = sine_range_and_rate(off[j], amp[j], om[j], shp[j])
        _check_in_box(f"{f} (offset +- amplitude)", lo, hi, box)
        _check_rate(f"{f} (amplitude * omega)", rt, box)
        params = (("offset", tuple(off.tolist())), ("amplitude", tuple(amp.tolist())),
                  ("omega", tuple(om.tolist())), ("phase", tuple(ph.tolist())), ("shape", tuple(shp)))
        desc = "; ".join(f"{nm} = {o:g} + {a:g} {sh}({w:g} t{'' if p == 0 else f' + {p:g}'})"
                         for nm, o, a, sh, w, p in zip(box.names, off, amp, shp, om, ph))
    elif kind == "ramp":
        for k in ("start", "end", "duration"):
            if k not in table:
                raise ValueError(f"{f}.{k}: missing (a ramp needs start, end and duration)")
        a, b = _vec(table["start"], f"{f}.start", s), _vec(table["end"], f"{f}.end", s)
        d = _num(table["duration"], f"{f}.duration")
        if not d > 0:
            raise ValueError(f"{f}.duration: expected a positive time in seconds, got {d}")
        _check_in_box(f"{f}.start/end", np.minimum(a, b), np.maximum(a, b), box)
        _check_rate(f"{f} (|end - start| / duration)", np.abs(b - a) / d, box)
        params = (("start", tuple(a.tolist())), ("end", tuple(b.tolist())), ("duration", d))
        desc = f"ramp {a.tolist()} -> {b.tolist()} over {d:g} s, then held"
    elif kind == "random":
        seed = table.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"{f}.seed: expected a non-negative integer, got {seed!r}")
        p = _num(table.get("period", 1.0), f"{f}.period")
        hz = _num(table.get("horizon", 3600.0), f"{f}.horizon")
        fr = _num(table.get("rate_fraction", 1.0), f"{f}.rate_fraction")
        if not p > 0:
            raise ValueError(f"{f}.period: expected a positive knot spacing in seconds, got {p}")
        if not hz >= p or hz / p > MAX_SAMPLES:
            raise ValueError(f"{f}.horizon: expected a horizon >= period and at most {MAX_SAMPLES} knots, got {hz}")
        if not 0 < fr <= 1:
            raise ValueError(f"{f}.rate_fraction: expected a fraction in (0, 1] of the rate bounds, got {fr}")
        params = (("seed", int(seed)), ("period", p), ("horizon", hz), ("rate_fraction", fr))
        desc = (f"random piecewise-linear in the box, knots every {p:g} s, slopes <= {fr:g} x the rate bounds, "
                f"seed {seed}, held after {hz:g} s")
    else:  # samples
        if ("file" in table) == ("t" in table or "values" in table):
            raise ValueError(f"{f}: samples need either 'file' (CSV rows t, rho_1..rho_s) or 't' and 'values'")
        if "file" in table:
            if not isinstance(table["file"], str):
                raise ValueError(f"{f}.file: expected a file name, got {table['file']!r}")
            path = Path(table["file"])
            if not path.is_absolute() and base_dir is not None:
                path = base_dir / path
            if not path.is_file():
                raise ValueError(f"{f}.file: {str(path)!r} is not a file")
            t, v = _samples_from_file(path, s, reader)
            where = f"{f}.file {path}"
        else:
            for k in ("t", "values"):
                if k not in table:
                    raise ValueError(f"{f}.{k}: missing (inline samples need t and values)")
            if not isinstance(table["t"], list) or not isinstance(table["values"], list):
                raise ValueError(f"{f}.t/values: expected lists (t: times; values: one row of {s} per time)")
            t = np.array([_num(x, f"{f}.t[{i}]") for i, x in enumerate(table["t"])])
            v = np.array([_vec(r, f"{f}.values[{i}]", s) for i, r in enumerate(table["values"])]).reshape(-1, s)
            where = f"{f}.values"
            if v.shape[0] != t.size:
                raise ValueError(f"{f}.values: expected {t.size} rows (one per time), got {v.shape[0]}")
        if not 2 <= t.size <= MAX_SAMPLES:
            raise ValueError(f"{where}: expected 2 to {MAX_SAMPLES} samples, got {t.size}")
        if not np.all(np.isfinite(t)) or not np.all(np.isfinite(v)) or np.any(np.diff(t) <= 0):
            raise ValueError(f"{where}: expected finite values and strictly increasing times")
        _check_in_box(where, v.min(axis=0), v.max(axis=0), box)
        _check_rate(f"{where} (slopes between samples)", np.max(np.abs(np.diff(v, axis=0)) / np.diff(t)[:, None],
                                                               axis=0), box)
        params = (("t", tuple(t.tolist())), ("values", tuple(map(tuple, v.tolist()))))
        desc = f"{t.size} samples over [{t[0]:g}, {t[-1]:g}] s, linear between them, held outside"
    return ScheduleSpec(kind, params, per, desc)


def default_schedule_spec(box) -> ScheduleSpec:
    """The schedule of a plant file without ``[schedule]``: rho_j = c_j + r_j sin(omega_j t), c the
    box's centre, r its half-width, omega_j = min(1 rad/s, rate_j / r_j) (so |rho_j'| stays within
    the rate bound; rate 0 gives the constant c_j), and a switch period of 1 s."""
    c = 0.5 * (box.lower + box.upper)
    r = 0.5 * (box.upper - box.lower)
    om = np.array([1.0 if not np.isfinite(v) else min(1.0, float(v) / rj) for v, rj in zip(box.rate, r)])
    amp = np.where(om > 0, r, 0.0)
    table = {"kind": "sine", "offset": c.tolist(), "amplitude": amp.tolist(), "omega": om.tolist()}
    spec = parse_schedule(table, box)
    return ScheduleSpec(spec.kind, spec.params, DEFAULT_SWITCH_PERIOD_S,
                        "default (no [schedule]): " + spec.description, declared=False)


def schedule_spec_for(plant) -> ScheduleSpec:
    """The plant file's ``[schedule]``, or :func:`default_schedule_spec` of its box."""
    return plant.schedule if getattr(plant, "schedule", None) is not None else default_schedule_spec(plant.box)
