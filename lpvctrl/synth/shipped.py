"""Certified controllers shipped with the project, re-checked by content before any use.

A controller synthesised for a zero-order hold (the robots' physical plants) is certified by the
held-loop LMI of :mod:`lpvctrl.lmi.hold`: solving it takes minutes (the VTOL's, with its rotor
lag and the mismatch channel, the longest), checking a solution takes a fraction of a second
(numpy eigenvalues of every vertex LMI at the stored multipliers). So the project ships, beside
each such plant file, the controller and the multipliers (P, R1, R2, G, D, the model-error
scalar, gamma) of each of its held-loop certificates: ``lpvctrl/examples/certified/<plant>.json``.

Nothing in such a file is trusted. It is used in place of a synthesis only when
- its content hash is what was written, its format and shapes are right;
- it was made from this plant (the canonical plant data's sha256, comments and layout aside) with
  these options (the synthesis options, defaults filled in, and the certificate options);
- and its certificates hold **in this run**: :func:`lpvctrl.certify.hold_certificate` with the
  stored multipliers as its analysis (every vertex LMI and a grid between them re-checked by
  numpy, the frozen spectra and H-inf peaks computed again): the certificate the controller then
  carries is the one computed here, not the one written in the file.
Anything else is a miss with a one-line reason on stderr, and the controller is synthesised as
usual. Unlike the synthesis cache, the key holds no code fingerprint: a check by content needs
none, and a shipped controller stays valid across code changes that leave its plant and options
alone (the test suite checks that every shipped file still matches its plant file).

``python -m sim.certified write ROBOT`` writes a robot's file from the one cache;
``python -m sim.certified check`` re-checks every shipped file.
"""

from __future__ import annotations

import hashlib
import json
import sys
from importlib import resources
from pathlib import Path

import numpy as np

from lpvctrl.model.controller import GAIN_KEYS, MAX_CONTROLLER_BYTES, Controller
from lpvctrl.model.plantfile import plant_sha256, read_capped

__all__ = ["FORMAT", "shipped_path", "ShippedController", "find", "held_values", "write"]

FORMAT = "lpvctrl-certified/1"


def shipped_path(name: str) -> Path:
    """Where the shipped certified controller of plant ``name`` (a plant file's stem) lives."""
    return Path(str(resources.files("lpvctrl") / "examples" / "certified" / f"{Path(name).stem}.json"))


def _sha(data: dict) -> str:
    text = json.dumps({k: v for k, v in data.items() if k != "sha256"}, sort_keys=True, separators=(",", ":"),
                      allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _canon(obj):
    """JSON-normal form (what a round trip through the file gives) for comparing options."""
    return json.loads(json.dumps(obj, sort_keys=True, default=str))


def _arr(v, shape, what: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != tuple(shape) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what}: expected a finite {tuple(shape)} array, got shape {a.shape}")
    return a


def held_values(plant, ctrl: Controller, entry: dict, hold: float, mismatch, model_error) -> dict:
    """The multipliers of one stored held-loop certificate as :func:`lpvctrl.lmi.hold.hold_lmi`
    takes them (the gains from ``ctrl``), every shape checked against ``plant`` and the channels
    of ``mismatch`` / ``model_error``. ValueError naming the field otherwise."""
    from lpvctrl.lmi.hold import hold_channels, model_error_channel

    d, s, nw = 2 * plant.n, plant.s, plant.nw
    chans = hold_channels(plant, mismatch)
    me = model_error_channel(plant, model_error)
    rs = [len(c.rows) for c in chans]
    v = entry.get("values")
    if not isinstance(v, dict):
        raise ValueError("values: expected a table of multipliers")
    P = v.get("P")
    if not isinstance(P, list) or len(P) != s + 1:
        raise ValueError(f"values.P: expected {s + 1} (d, d) coefficients, got {type(P).__name__}")
    out = {"gains": {k: [np.asarray(c) for c in ctrl.gains[k]] for k in GAIN_KEYS},
           "P": [_arr(p, (d, d), f"values.P[{i}]") for i, p in enumerate(P)],
           "R1": _arr(v.get("R1"), (d, d), "values.R1"), "R2": _arr(v.get("R2"), (d, d), "values.R2"),
           "G": _arr(v.get("G"), (4 * d + nw + sum(rs) + (me.rp if me is not None else 0), d), "values.G")}
    D = v.get("D", [])
    if not isinstance(D, list) or len(D) != len(rs):
        raise ValueError(f"values.D: expected {len(rs)} channel multipliers, got {D!r:.80}")
    out["D"] = [_arr(Dk, (r, r), f"values.D[{k}]") for k, (Dk, r) in enumerate(zip(D, rs))]
    out["dm"] = None if me is None else _arr(v.get("dm"), (1, 1), "values.dm")
    g = v.get("gamma")
    if not isinstance(g, (int, float)) or isinstance(g, bool) or not np.isfinite(g) or g <= 0:
        raise ValueError(f"values.gamma: expected a finite gamma > 0, got {g!r}")
    out["gamma"] = float(g)
    return out


def _values_to_json(values: dict) -> dict:
    out = {"P": [np.asarray(p).tolist() for p in values["P"]], "R1": np.asarray(values["R1"]).tolist(),
           "R2": np.asarray(values["R2"]).tolist(), "G": np.asarray(values["G"]).tolist(),
           "D": [np.asarray(Dk).tolist() for Dk in values.get("D", [])], "gamma": float(values["gamma"])}
    if values.get("dm") is not None:
        out["dm"] = np.asarray(values["dm"]).reshape(1, 1).tolist()
    return out


def _analysis(plant, hold: float, values: dict, mismatch, model_error):
    """A :class:`lpvctrl.lmi.hold.HoldAnalysis` of the stored multipliers (not yet checked: the
    certificate re-checks it)."""
    from lpvctrl.lmi.hold import HoldAnalysis, analysis_shape

    n, size, nv = analysis_shape(plant, mismatch, model_error)
    return HoldAnalysis(values["gamma"], float(hold), float(plant.delay.tau_bar), values, n_lmis=n, lmi_size=size,
                        n_vars=nv, status="shipped multipliers, re-checked by numpy, no solver")


class ShippedController:
    """A shipped file that passed the checks that need no certificate: hash, format, plant,
    options. :meth:`controller` and :meth:`certificate` then re-check the certificates."""

    def __init__(self, path: Path, data: dict, ctrl: Controller):
        self.path, self.data, self.ctrl = path, data, ctrl

    def _entry(self, role: str, options: dict) -> dict | None:
        for e in self.data.get("certificates", []):
            if isinstance(e, dict) and e.get("role") == role and e.get("options") == _canon(options):
                return e
        return None

    def certificate(self, plant, ctrl: Controller, options: dict):
        """The held-loop certificate of ``ctrl`` under certificate ``options`` (those of
        :func:`lpvctrl.synth.cache.cached_certificate`, with ``hold``) from the stored
        multipliers, computed in this run; None when the file has none for these options or for
        these gains. Raises ValueError when the stored multipliers are malformed."""
        from lpvctrl.certify.certificate import hold_certificate

        e = self._entry("certificate", options)
        if e is None or "hold" not in options or not _same_gains(ctrl, self.ctrl):
            return None
        hold = float(options["hold"])
        vals = held_values(plant, ctrl, e, hold, options.get("mismatch"), options.get("model_error"))
        mismatch, model_error = options.get("mismatch"), options.get("model_error")
        return hold_certificate(plant, ctrl, hold, mismatch=mismatch, model_error=model_error,
                                analysis=_analysis(plant, hold, vals, mismatch, model_error))

    def controller(self, plant, full_options: dict):
        """(controller, certificate) with the synthesis's held-loop certificate computed in this
        run from the stored multipliers; raises ValueError if the file has none or it fails."""
        from lpvctrl.certify.certificate import hold_certificate

        hold = full_options.get("hold")
        e = self._entry("synthesis", full_options)
        if not hold or e is None:
            raise ValueError("it holds no held-loop certificate of the synthesis")
        mismatch = full_options.get("hold_mismatch") or full_options.get("mismatch")
        vals = held_values(plant, self.ctrl, e, float(hold), mismatch, None)
        cert = hold_certificate(plant, self.ctrl, float(hold), mismatch=mismatch, gamma_claim=vals["gamma"],
                                analysis=_analysis(plant, float(hold), vals, mismatch, None))
        if not cert.passed:
            raise ValueError("its held-loop certificate does not hold here:\n" + cert.summary())
        return self.ctrl, cert


def _same_gains(a: Controller, b: Controller) -> bool:
    return all(len(a.gains[k]) == len(b.gains[k]) and all(np.array_equal(np.asarray(x), np.asarray(y))
                                                          for x, y in zip(a.gains[k], b.gains[k])) for k in GAIN_KEYS)


def find(name: str, plant, full_options: dict | None, *, path: str | Path | None = None,
         quiet: bool = False) -> ShippedController | None:
    """The shipped controller of plant file ``name`` if there is one made for ``plant`` (by
    content) with the synthesis options ``full_options`` (None: any; the certificates are
    matched by their own options and the gains); None otherwise, with a one-line reason on
    stderr when a file exists but is not used. ``path``: another file than :func:`shipped_path`."""
    path = shipped_path(name) if path is None else Path(path)
    if not path.is_file():
        return None

    def miss(why: str):
        if not quiet:
            print(f"shipped controller {path.name} not used because {why}", file=sys.stderr)
        return None

    try:
        data = json.loads(read_capped(path, "shipped controller", MAX_CONTROLLER_BYTES).decode("utf-8"))
    except (ValueError, OSError) as exc:
        return miss(f"it cannot be read ({str(exc)[:200]})")
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        return miss(f"its format is not {FORMAT!r}")
    if data.get("sha256") != _sha(data):
        return miss("its content hash does not match (edited after it was written)")
    if data.get("plant_sha256") != plant_sha256(plant):
        return miss("it was made for other plant data (the plant file changed since)")
    if full_options is not None and data.get("options") != _canon(full_options):
        return miss("it was made with other synthesis options")
    try:
        ctrl = Controller.from_dict(data.get("controller"), source=str(path))
        ctrl.check_plant(plant)
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        return miss(f"its controller is malformed ({str(exc)[:200]})")
    return ShippedController(path, data, ctrl)


def held_certificates(plant, ctrl: Controller, full_options: dict, certificate_options: dict | None = None
                      ) -> list[tuple[str, dict, dict]]:
    """(role, options, multipliers) of each held-loop certificate of ``ctrl`` for :func:`write`: the
    synthesis's (``full_options``' hold and hold mismatch) and, with ``certificate_options``, the
    physical one (:func:`lpvctrl.synth.cache.cached_certificate`'s options with ``hold``). Each is
    :func:`lpvctrl.lmi.hold.hold_analysis` (answered by the witness store where the synthesis solved
    it; else solved). ValueError if the plant has no hold or an analysis does not hold."""
    from lpvctrl.lmi.hold import hold_analysis

    if not full_options.get("hold"):
        raise ValueError(f"plant {plant.name!r}: no [design].hold_period: only held-loop certificates are shipped "
                         "(their multipliers are the certificate)")
    hold = float(full_options["hold"])
    a = hold_analysis(plant, ctrl, hold, mismatch=full_options.get("hold_mismatch") or full_options.get("mismatch"))
    if not a.holds or abs(a.gamma - ctrl.gamma) > 1e-6 * ctrl.gamma:
        raise ValueError(f"plant {plant.name!r}: the held-loop analysis of the controller gives gamma {a.gamma:.6g} "
                         f"(holds: {a.holds}), not its gamma {ctrl.gamma:.6g}")
    out = [("synthesis", full_options, a.values)]
    if certificate_options is not None:
        a2 = hold_analysis(plant, ctrl, float(certificate_options["hold"]), mismatch=certificate_options.get("mismatch"),
                           model_error=certificate_options.get("model_error"))
        if not a2.holds:
            raise ValueError(f"plant {plant.name!r}: the physical certificate's held-loop analysis does not hold")
        out.append(("certificate", certificate_options, a2.values))
    return out


def write(name: str, plant, ctrl: Controller, full_options: dict, certificates: list[tuple[str, dict, dict]], path: str | Path | None = None) -> Path:
    """Write the shipped file of plant ``name``: ``ctrl`` and its held-loop certificates, each
    (role "synthesis" or "certificate", its options, the multipliers of its
    :class:`lpvctrl.lmi.hold.HoldAnalysis`). Written atomically."""
    from lpvctrl.atomic import write_json_atomic

    info = {k: v for k, v in ctrl.info.items() if k not in ("cache_key", "entry_sha256")}
    import dataclasses

    data = {"format": FORMAT, "plant": Path(name).stem, "plant_sha256": plant_sha256(plant),
            "options": _canon(full_options),
            "controller": dataclasses.replace(ctrl, info=info).to_dict(),
            "certificates": [{"role": role, "options": _canon(opts), "values": _values_to_json(vals)}
                             for role, opts, vals in certificates]}
    data = _canon(data)
    data["sha256"] = _sha(data)
    out = Path(path) if path is not None else shipped_path(name)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(data, out)
    return out
