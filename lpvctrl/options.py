"""The options of an analysis and a synthesis as types, parsed once at the door ("parse, don't validate").

One type per option, defined here once and used by every layer above (``lmi``, ``certify``,
``synth``, ``app``) and by ``python -m sim.*``:

- :class:`DelayRate`: what the certificate assumes about tau_dot: ``grad`` (tau_dot = grad tau .
  rho_dot), ``any`` (Q = 0, any rate: sample-and-hold, lost packets; MATH §9.1) or a bound
  ``|tau_dot| <= d`` with d in [0, 1); its ``tau_dot`` at a rate vertex, its ``tau_dot_max`` on a
  box, a human description and its JSON form (``"grad"``, ``"any"`` or the number d).
- small string enums for the choices: :class:`Mode`, :class:`Region`, :class:`Form`,
  :class:`Functional`, :class:`Multiplier`, :class:`ControllerRho`, :class:`CertificateKind`.
  They are :class:`enum.StrEnum`, so a member equals its string (``Region.BOX == "box"``) and is
  written to JSON as that string: files and cache keys are those of the plain strings.
- :class:`AnalysisOptions` and :class:`SynthesisOptions`: frozen dataclasses whose construction
  parses every field (strings, numbers or the types above) and refuses every combination that no
  certificate covers, with a message naming the field, what was expected and what was given.
  Rules that need the plant (a vertex-exact synthesis LMI, one mismatch bound per parameter) are
  :meth:`SynthesisOptions.check_plant` and :meth:`AnalysisOptions.check_plant` (and the
  vertex-exact synthesis LMI of the fast certificates, the LMI layer's check).

A refusal is an :class:`OptionError` (a ``ValueError``): its text names the fields as Python
spells them (``delay_rate``); :meth:`OptionError.for_flags` the same refusal as the command
line spells it (``--delay-rate``), which :mod:`lpvctrl.app.flags` prints.

This module imports nothing heavy (numpy only when a plant is checked): the command line's
parsers use it for ``--help``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields, replace

__all__ = ["OptionError", "DelayRate", "GRAD", "ANY", "Mode", "Region", "Form", "Functional", "Multiplier",
           "ControllerRho", "CertificateKind", "AnalysisOptions", "SynthesisOptions", "parse_mismatch", "json_value"]


class OptionError(ValueError):
    """A refused option value or combination. ``str(exc)``: the message with the Python names
    (``delay_rate``); :meth:`for_flags`: with the command line's (``--delay-rate``)."""

    def __init__(self, message: str, flags: str | None = None):
        super().__init__(message)
        self.flags = flags

    def for_flags(self) -> str:
        """The message as the command line spells it (the Python one where none was given)."""
        return self.flags if self.flags is not None else str(self)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _alternatives(values) -> str:
    q = [repr(str(v)) for v in values]
    return q[0] if len(q) == 1 else ", ".join(q[:-1]) + " or " + q[-1]


# ----------------------------------------------------------------------------- the delay rate
@dataclass(frozen=True, eq=False)
class DelayRate:
    """What a certificate assumes about the delay's rate tau_dot.

    kind: ``"grad"`` (tau_dot = grad tau . rho_dot at each rate vertex, MATH §3.3), ``"any"``
    (Q = 0: the functional has no term whose derivative contains tau_dot, MATH §9.1) or
    ``"bounded"`` (|tau_dot| <= bound, imposed at tau_dot = bound: Theta_het increases with
    tau_dot). Build one with :meth:`parse`; it compares equal to its JSON form (``"grad"``,
    ``"any"`` or the bound as a float), so code written for the string options still reads it.
    """

    kind: str
    bound: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("grad", "any", "bounded"):
            raise OptionError(f"delay_rate: expected kind 'grad', 'any' or 'bounded', got {self.kind!r}")
        if self.kind == "bounded":
            b = self.bound
            if isinstance(b, bool) or not isinstance(b, (int, float)) or not 0.0 <= b < 1.0:
                raise OptionError(f"delay_rate: expected a bound d in [0, 1) on |tau_dot|, got {b!r}")
            object.__setattr__(self, "bound", float(b))
        elif self.bound is not None:
            raise OptionError(f"delay_rate: {self.kind!r} takes no bound, got {self.bound!r}")

    @classmethod
    def parse(cls, value, field: str = "delay_rate") -> "DelayRate":
        """``"grad"``, ``"any"``, a number d in [0, 1) (or its text), or a DelayRate (returned as
        it is). OptionError naming ``field`` otherwise."""
        if isinstance(value, DelayRate):
            return value
        if value in ("grad", "any"):
            return GRAD if value == "grad" else ANY
        v = value
        if isinstance(v, str):
            try:
                v = float(v)
            except ValueError:
                v = None
        if v is None or isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v < 1.0:
            raise OptionError(f"{field}: expected 'grad', 'any' or a bound d in [0, 1) on |tau_dot|, got {value!r}",
                              flags=f"{_flag(field)}: expected 'grad', 'any' or a bound on |tau_dot| in [0, 1), "
                                    f"got {value!r}")
        return cls("bounded", float(v))

    # -- what it is
    @property
    def is_grad(self) -> bool:
        return self.kind == "grad"

    @property
    def is_any(self) -> bool:
        return self.kind == "any"

    @property
    def uses_Q(self) -> bool:
        """Whether the functional keeps its Q term (every kind but ``any``)."""
        return self.kind != "any"

    def tau_dot(self, delay, box):
        """tau_dot(rho_dot) -> float at a rate vertex: grad . rho_dot, the bound d, or 0 for
        ``any`` (where it never enters). ``grad`` needs grad_j = 0 wherever rate_j = inf (else
        tau_dot is unbounded): OptionError naming ``delay.grad`` otherwise."""
        if self.kind == "any":
            return lambda rd: 0.0
        if self.kind == "bounded":
            d = self.bound
            return lambda rd: d
        import numpy as np

        grad = np.asarray(delay.grad, float)
        bad = [box.names[j] for j in range(box.s) if grad[j] != 0 and not np.isfinite(box.rate[j])]
        if bad:
            raise OptionError(
                f"delay.grad: tau depends on {bad}, whose rate bound is inf, so tau_dot is unbounded; "
                f"certify with delay_rate='any' (Q = 0, MATH §9.1) or give those parameters a finite rate")
        return lambda rd: float(np.asarray(rd, float) @ grad)

    def tau_dot_max(self, delay, box) -> float | None:
        """sup |tau_dot| the certificate covers on ``box``: sum |grad_j| rate_j over the parameters
        tau depends on (``grad``), the bound (``bounded``) or None (``any``: no bound needed)."""
        if self.kind == "any":
            return None
        if self.kind == "bounded":
            return self.bound
        import numpy as np

        grad = np.asarray(delay.grad, float)
        dep = grad != 0
        return float(np.abs(grad[dep]) @ np.asarray(box.rate, float)[dep])

    def describe(self) -> str:
        """One phrase for an LMI's label: ``grad tau . rho_dot``, ``any (Q = 0)``, ``|tau_dot| <= d``."""
        if self.kind == "any":
            return "any (Q = 0)"
        if self.kind == "grad":
            return "grad tau . rho_dot"
        return f"|tau_dot| <= {self.bound:g}"

    # -- JSON (files, cache keys) and text
    def to_json(self):
        """``"grad"``, ``"any"`` or the bound (a float): the form every file and cache key holds."""
        return self.bound if self.kind == "bounded" else self.kind

    @classmethod
    def from_json(cls, value, field: str = "delay_rate") -> "DelayRate":
        """The inverse of :meth:`to_json` (files are untrusted: OptionError naming ``field``)."""
        if isinstance(value, DelayRate):
            raise OptionError(f"{field}: expected 'grad', 'any' or a number in a file, got a DelayRate")
        return cls.parse(value, field)

    def __str__(self) -> str:
        return self.kind if self.kind != "bounded" else f"{self.bound:g}"

    def __float__(self) -> float:
        if self.kind != "bounded":
            raise TypeError(f"delay_rate {self.kind!r} is not a number (only a bound d is)")
        return self.bound

    def __repr__(self) -> str:
        # the JSON form's repr: messages that quote an option ({x!r}) and the witness store's
        # problem keys read the same for the type as for the string it replaced
        return repr(self.to_json())

    def __eq__(self, other) -> bool:
        if isinstance(other, DelayRate):
            return (self.kind, self.bound) == (other.kind, other.bound)
        if isinstance(other, bool):
            return False
        if isinstance(other, str):
            return self.kind != "bounded" and other == self.kind
        if isinstance(other, (int, float)):
            return self.kind == "bounded" and float(other) == self.bound
        return NotImplemented

    def __hash__(self) -> int:
        return hash(self.to_json())


GRAD = DelayRate("grad")
ANY = DelayRate("any")


# ----------------------------------------------------------------------------- the choices
class _Choice(enum.StrEnum):
    """A string enum with :meth:`parse`: the value or a member; OptionError naming the field.
    ``str``, ``format``, JSON and ``repr`` give the plain string (so messages quoting an option
    and the witness store's problem keys are those of the string it replaced)."""

    def __repr__(self) -> str:
        return repr(self.value)

    @classmethod
    def parse(cls, value, field: str | None = None):
        if isinstance(value, cls):
            return value
        try:
            return cls(value)
        except ValueError:
            name = field or _FIELDS[cls]
            raise OptionError(f"{name}: expected {_alternatives(cls)}, got {value!r}",
                              flags=f"{_flag(name)}: expected {_alternatives(cls)}, got {value!r}") from None


class Mode(_Choice):
    """Where the synthesis LMIs are imposed: at the box's vertices (exact for a multi-affine LMI) or on a grid."""

    VERTEX = "vertex"
    GRID = "grid"


class Region(_Choice):
    """Where an analysis certifies: on a grid of points, or on the whole box (vertices + multi-convexity)."""

    GRID = "grid"
    BOX = "box"


class Form(_Choice):
    """The analysis LMI imposed: its reduced form falling back to Theta_het, the reduced form only, or Theta_het."""

    REDUCED = "reduced"
    REDUCED_ONLY = "reduced-only"
    SCHUR = "schur"


class Functional(_Choice):
    """The Lyapunov-Krasovskii functional of an analysis: Jensen's (Theta_het) or the augmented Wirtinger one."""

    JENSEN = "jensen"
    WIRTINGER = "wirtinger"


class Multiplier(_Choice):
    """The S-procedure multiplier of a mismatch channel: a full symmetric D_j > 0 or MATH's eps_j I."""

    FULL = "full"
    SCALAR = "scalar"


class ControllerRho(_Choice):
    """Which rho the controllers run on when each agent has its own: their agent's rho_i, or the common rho_bar."""

    OWN = "own"
    COMMON = "common"


class CertificateKind(_Choice):
    """The certificate a synthesis ends with: full (whole box, grid cross-check, re-checks), fast or claim."""

    FULL = "full"
    FAST = "fast"
    CLAIM = "claim"


#: the field each choice is named by in a refusal (unless the caller names another)
_FIELDS = {Mode: "mode", Region: "region", Form: "form", Functional: "functional", Multiplier: "multiplier",
           ControllerRho: "controller_rho", CertificateKind: "certificate"}


def parse_mismatch(value, field: str = "mismatch", s: int | None = None, params=()) -> tuple[float, ...] | None:
    """None, or one finite bound >= 0 per scheduling parameter (a sequence, or text "D1,D2,..."),
    as a tuple of floats; ``s``: how many there must be (unchecked when None)."""
    if value is None:
        return None
    vals = value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        vals = [float(value)]
    elif isinstance(value, str):
        try:
            vals = [float(t) for t in value.split(",")]
        except ValueError:
            vals = None
    else:
        items = value.tolist() if hasattr(value, "tolist") else value  # a numpy array (0-d: one bound)
        items = items if isinstance(items, (list, tuple)) else [items]
        try:
            vals = None if any(isinstance(v, bool) for v in items) else [float(v) for v in items]
        except (TypeError, ValueError):
            vals = None
    if vals is None or (s is not None and len(vals) != s) or not vals \
            or any(not (v >= 0 and math.isfinite(v)) for v in vals):
        n = f"{s} " if s is not None else ""
        per = f" (one per parameter {list(params)})" if params else " (one per parameter)"
        raise OptionError(f"{field}: expected {n}finite bounds >= 0{per}, got {value!r}",
                          flags=f"{_flag(field)}: expected {n}comma-separated bounds >= 0{per}, got {value!r}")
    return tuple(vals)


def _has_mismatch(m) -> bool:
    return m is not None and any(v != 0 for v in m)


# ----------------------------------------------------------------------------- analysis
@dataclass(frozen=True)
class AnalysisOptions:
    """The options of one analysis LMI (MATH §3.3, §9) of a fixed controller.

    delay_rate: :class:`DelayRate`; mismatch: dbar (s,) per parameter or None (MATH §9.3);
    controller_rho: which rho the controllers run on under a mismatch; region: where it is
    certified; multiplier: of the mismatch channels; functional: Jensen's or Wirtinger's; form:
    the LMI imposed (the Wirtinger functional has no reduced form: ``form`` becomes ``schur``).

    Rules held by construction: the Wirtinger functional needs ``delay_rate`` grad (its LMI is
    affine but not monotone in tau_dot, so a bound d does not cover it) and no mismatch.
    """

    delay_rate: DelayRate = GRAD
    mismatch: tuple[float, ...] | None = None
    controller_rho: ControllerRho = ControllerRho.OWN
    region: Region = Region.BOX
    multiplier: Multiplier = Multiplier.FULL
    functional: Functional = Functional.JENSEN
    form: Form = Form.REDUCED

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("delay_rate", DelayRate.parse(self.delay_rate))
        set_("mismatch", parse_mismatch(self.mismatch))
        for f, cls in (("controller_rho", ControllerRho), ("region", Region), ("multiplier", Multiplier),
                       ("functional", Functional), ("form", Form)):
            set_(f, cls.parse(getattr(self, f), f))
        if self.functional == Functional.WIRTINGER:
            if self.has_mismatch:
                raise OptionError("functional='wirtinger': mismatch channels are not supported (use functional='jensen')",
                                  flags=f"--functional wirtinger: needs --delay-rate grad and no --mismatch, got "
                                        f"--mismatch {','.join(map(str, self.mismatch))}")
            if not self.delay_rate.is_grad:
                raise OptionError(
                    "functional='wirtinger': needs delay_rate 'grad' (tau_dot enters the augmented LKF's derivative, "
                    f"so it must be bounded and known at each rate vertex), got {self.delay_rate.to_json()!r}",
                    flags=f"--functional wirtinger: needs --delay-rate grad and no --mismatch, got --delay-rate "
                          f"{self.delay_rate}")
            set_("form", Form.SCHUR)

    @property
    def has_mismatch(self) -> bool:
        """A mismatch with a nonzero bound (an all-zero one covers what no mismatch covers)."""
        return _has_mismatch(self.mismatch)

    def check_plant(self, plant) -> "AnalysisOptions":
        """The rules that need the plant: one mismatch bound per parameter, and (``grad``) a
        bounded tau_dot. Returns self."""
        if self.mismatch is not None:
            parse_mismatch(self.mismatch, "mismatch", plant.s, plant.params)
        self.delay_rate.tau_dot(plant.delay, plant.box)
        return self

    def to_json(self) -> dict:
        return {f.name: json_value(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_json(cls, d: dict) -> "AnalysisOptions":
        return cls(**_known_keys(cls, d, "analysis options"))


# ----------------------------------------------------------------------------- synthesis
@dataclass(frozen=True)
class SynthesisOptions:
    """The options that shape a synthesis (:func:`lpvctrl.synth.synthesize`) and its certificate.

    mode / grid: where the synthesis LMIs are imposed (grid: points per axis, only in grid mode);
    delay_rate, mismatch, controller_rho: as in :class:`AnalysisOptions` (the synthesis designs
    for the mismatch); certificate: its kind; certify_result: whether it is certified at all;
    certify_region: where; hold / hold_iter / hold_mismatch: the controllers' zero-order hold of
    u (s), the V-K rounds on the held loop, a plant-side mismatch covered by the hold stage only.

    Rules held by construction: grid only with mode grid (an integer >= 2); the hold needs
    delay_rate any, certify_result, with a mismatch controller_rho common, and either mismatch or
    hold_mismatch; hold_mismatch only with a hold; the fast and claim certificates need
    delay_rate grad, no mismatch and certify_region box (and a vertex-exact plant:
    :meth:`check_plant`).
    """

    mode: Mode = Mode.VERTEX
    grid: int | None = None
    delay_rate: DelayRate = GRAD
    mismatch: tuple[float, ...] | None = None
    controller_rho: ControllerRho = ControllerRho.OWN
    certificate: CertificateKind = CertificateKind.FULL
    certify_result: bool = True
    certify_region: Region = Region.BOX
    hold: float | None = None
    hold_iter: int = 6
    hold_mismatch: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        set_("mode", Mode.parse(self.mode))
        set_("delay_rate", DelayRate.parse(self.delay_rate))
        set_("mismatch", parse_mismatch(self.mismatch))
        set_("hold_mismatch", parse_mismatch(self.hold_mismatch, "hold_mismatch"))
        set_("controller_rho", ControllerRho.parse(self.controller_rho))
        set_("certificate", CertificateKind.parse(self.certificate))
        set_("certify_region", Region.parse(self.certify_region, "certify_region"))
        g = self.grid
        if g is not None:
            if self.mode != Mode.GRID:
                raise OptionError(f"grid: only used with mode 'grid', got grid {g} with mode {self.mode!r}",
                                  flags=f"--grid: only used with --mode grid, got --grid {g} with --mode {self.mode}")
            if isinstance(g, bool) or not isinstance(g, int) or g < 2:
                raise OptionError(f"grid: expected an integer >= 2 points per axis, got {g!r}",
                                  flags=f"--grid: expected an integer >= 2 points per axis, got {g!r}")
        self._check_hold()
        if self.certify_result and self.certificate != CertificateKind.FULL:
            why = [w for w, bad in (("delay_rate 'grad'", not self.delay_rate.is_grad),
                                    ("no mismatch", self.mismatch is not None),
                                    ("certify_region 'box'", self.certify_region != Region.BOX)) if bad]
            if why:
                m = None if self.mismatch is None else list(self.mismatch)
                raise OptionError(
                    f"certificate {str(self.certificate)!r}: needs {', '.join(why)}; got delay_rate "
                    f"{self.delay_rate.to_json()!r}, mismatch {m!r}, certify_region {str(self.certify_region)!r} "
                    "(use certificate='full')",
                    flags=f"--certificate {self.certificate}: needs --delay-rate grad and no --mismatch; got "
                          f"--delay-rate {self.delay_rate}"
                          + ("" if m is None else f" and --mismatch {','.join(map(str, m))}") + " (use --certificate full)")

    def _check_hold(self) -> None:
        h = self.hold
        if h is None:
            if self.hold_mismatch is not None:
                raise OptionError("hold_mismatch: only with hold (the held-loop certificate covers it)")
            return
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h) or not h > 0:
            raise OptionError(f"hold: expected a control period > 0 (s), got {h!r}")
        object.__setattr__(self, "hold", float(h))
        if not self.delay_rate.is_any:
            raise OptionError(f"hold: the held-loop certificate is the Q = 0 functional, so it needs delay_rate 'any', "
                              f"got {self.delay_rate.to_json()!r}",
                              flags=f"hold T_c = {h:g} s (--hold or the plant file's design.hold_period): the held-loop "
                                    f"certificate is the Q = 0 functional, so it needs --delay-rate any, got "
                                    f"{self.delay_rate.to_json()!r} (--hold none: a continuous-time controller)")
        if self.mismatch is not None and self.controller_rho != ControllerRho.COMMON:
            raise OptionError(f"hold with mismatch: the held-loop certificate covers the plant-side mismatch "
                              f"(controller_rho 'common'), got controller_rho {str(self.controller_rho)!r}",
                              flags=f"--hold with --mismatch: the held-loop certificate covers the plant-side mismatch "
                                    f"(--controller-rho common), got {str(self.controller_rho)!r}")
        if not self.certify_result:
            raise OptionError("hold: the controller for the hold is certified by construction; certify_result=False "
                              "is not available with it")
        if self.hold_mismatch is not None and self.mismatch is not None:
            raise OptionError("hold_mismatch: expected either mismatch (in the synthesis too) or hold_mismatch "
                              "(in the hold stage only), got both")
        it = self.hold_iter
        if isinstance(it, bool) or not isinstance(it, int) or it < 0:
            raise OptionError(f"hold_iter: expected a number of V-K rounds >= 0, got {it!r}")

    def check_plant(self, plant) -> "SynthesisOptions":
        """The rules that need the plant: one mismatch bound per parameter of the plant (the
        vertex-exact LMI of :attr:`needs_vertex_exact_plant` is the LMI layer's check). Returns self."""
        for name in ("mismatch", "hold_mismatch"):
            m = getattr(self, name)
            if m is not None:
                parse_mismatch(m, name, plant.s, plant.params)
        return self

    @property
    def needs_vertex_exact_plant(self) -> bool:
        """The fast and claim certificates prove the synthesis LMI at the vertices, which covers
        the box only for a multi-affine LMI (``lpvctrl.lmi.synthesis.check_vertex_exactness``,
        which the synthesis runs before any solve)."""
        return self.certify_result and self.certificate != CertificateKind.FULL

    def analysis(self, **overrides) -> AnalysisOptions:
        """The analysis options its certificate uses (the same delay rate, mismatch and rho)."""
        kw = dict(delay_rate=self.delay_rate, mismatch=self.mismatch, controller_rho=self.controller_rho,
                  region=self.certify_region)
        kw.update(overrides)
        return AnalysisOptions(**kw)

    def replace(self, **changes) -> "SynthesisOptions":
        return replace(self, **changes)

    def keywords(self) -> dict:
        """The typed fields as keywords of :func:`lpvctrl.synth.synthesize` (which takes them as
        they are: parsing a typed value is the identity)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def to_json(self) -> dict:
        return {f.name: json_value(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_json(cls, d: dict) -> "SynthesisOptions":
        return cls(**_known_keys(cls, d, "synthesis options"))


def json_value(v):
    """The JSON form of an option value (a DelayRate, an enum, a tuple; anything else as it is)."""
    if isinstance(v, DelayRate):
        return v.to_json()
    if isinstance(v, enum.Enum):
        return str(v)
    if isinstance(v, tuple):
        return list(v)
    return v


def _known_keys(cls, d, what: str) -> dict:
    if not isinstance(d, dict):
        raise OptionError(f"{what}: expected a JSON object, got {type(d).__name__}")
    names = [f.name for f in fields(cls)]
    bad = [k for k in d if k not in names]
    if bad:
        raise OptionError(f"{what}: unknown keys {bad}; expected some of {names}")
    return dict(d)

