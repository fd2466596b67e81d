"""Whether a network run lies inside what its controller's certificate covers (MATH §3.4, §9).

A certified gamma bounds ||z||_2 / ||w||_2 of a run only if the run is one the certificate is
about: the common schedule rho_bar(t) in the box within the rate bounds, every delay in
[0, tau_bar] with the rate the certificate assumes (the plant's tau(rho_bar(t)) for a ``grad``
certificate, any rate for an ``any`` one, MATH §9.1), per-agent offsets within the certified
mismatch with the controllers on the rho the certificate says (MATH §9.3), pattern eigenvalues in
the certified range (any N, any switching among them), and, for the bound itself, a zero initial
state. :func:`run_coverage` checks a finished :class:`~lpvctrl.netsim.result.SimResult` against
the controller's recorded certificate, item by item, from what the run recorded (its meta and its
rho_common and tau arrays), so that ``lpvctrl simulate`` can say on every run what the
certificate covers and whether the run stayed inside it.

The rates are read from the recorded samples (finite differences over the recorded step): a
lower bound of the signal's true supremum rate, exact for the piecewise-linear schedules and
checked analytically when a plant file's ``[schedule]`` or a ``--schedule`` is parsed.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["run_coverage", "coverage_lines", "coverage_summary"]

#: the run's delay profile (its meta's delay.kind) in words
_DELAY_WORDS = {"PlantDelay": "the plant's tau(rho_bar(t))", "ConstantDelay": "a constant delay",
                "SampledExchange": "a sampled exchange", "FunctionDelay": "a user delay function"}

#: relative slack of every comparison (a recorded value equal to its bound is inside)
_TOL = 1e-9


def _le(v: float, bound: float) -> bool:
    return v <= bound + _TOL * max(1.0, abs(bound))


def _certificate(ctrl) -> tuple[dict | None, float | None, str]:
    """(coverage record, certified gamma, why none) of ``ctrl``'s passed certificate."""
    from lpvctrl.certify.certificate import Coverage
    from lpvctrl.model.controller import recorded_coverage

    cert = dict(getattr(ctrl, "info", {}) or {}).get("certificate")
    if not (isinstance(cert, dict) and cert.get("passed") is True):
        return None, None, "no passed certificate recorded with the controller"
    raw = recorded_coverage(ctrl)
    if raw is None:
        return None, None, "the controller's certificate records no coverage"
    try:
        cov = Coverage.from_dict(raw)
    except (KeyError, TypeError, ValueError) as exc:
        return None, None, f"the certificate's coverage record is unreadable ({exc})"
    g = cert.get("gamma_certified", ctrl.gamma)
    gamma = float(g) if isinstance(g, (int, float)) and not isinstance(g, bool) and math.isfinite(g) else None
    # JSON-normal (lists, not tuples): what the run file holds reads back equal
    return json.loads(json.dumps(cov.to_dict())) | {"_lines": cov.lines()}, gamma, ""


def _rates(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """max |dv/dt| per column over the recorded samples (finite differences; 0 with one sample)."""
    if t.size < 2:
        return np.zeros(v.shape[1:] if v.ndim > 1 else ())
    dt = np.diff(t)
    d = np.abs(np.diff(v, axis=0))
    return (d / dt.reshape((-1,) + (1,) * (v.ndim - 1))).max(axis=0)


def _item(name: str, inside: bool, run: str) -> dict[str, Any]:
    return {"name": name, "inside": bool(inside), "run": run}


def _schedule_items(t: np.ndarray, rb: np.ndarray, meta: dict, cov: dict) -> list[dict]:
    """box and rates: the recorded common rho_bar(t) against the certified box and rate bounds."""
    names, lo, hi = list(cov["params"]), np.asarray(cov["lower"], float), np.asarray(cov["upper"], float)
    if list(meta.get("params") or names) != names or rb.shape[1] != len(names):
        why = f"the run's parameters {meta.get('params')} are not the certificate's {names}"
        return [_item("box", False, why), _item("rates", False, why)]
    rmin, rmax = rb.min(axis=0), rb.max(axis=0)
    box = all(_le(lo[j], rmin[j]) and _le(rmax[j], hi[j]) for j in range(len(names)))
    rates = _rates(t, rb)
    fast = all(_le(float(r), float(b)) for r, b in zip(rates, cov["rate"]))
    return [_item("box", box, ", ".join(f"{n} in [{a:.4g}, {b:.4g}]" for n, a, b in zip(names, rmin, rmax))),
            _item("rates", fast, ", ".join(f"|d{n}/dt| <= {r:.4g}" for n, r in zip(names, rates)) + " (sampled)")]


def _delay_items(t: np.ndarray, tau: np.ndarray, meta: dict, cov: dict) -> list[dict]:
    """delay and delay_rate: tau(t) in [0, tau_bar], and its rate as the certificate assumes it
    (``grad``: the plant's tau(rho_bar(t)) only; a bound: |tau_dot| within it; ``any``: any profile)."""
    from lpvctrl.options import DelayRate

    tau_max = float(meta.get("tau_max", tau.max() if tau.size else 0.0))
    tau_min = float(tau.min()) if tau.size else 0.0
    items = [_item("delay", tau_min >= 0.0 and _le(tau_max, float(cov["tau_bar"])),
                   f"tau in [{tau_min:.4g}, {tau_max:.4g}] s")]
    kind = str((meta.get("delay") or {}).get("kind", "PlantDelay"))
    what = _DELAY_WORDS.get(kind, kind)
    rate = DelayRate.parse(cov["delay_rate"], "coverage.delay_rate")
    sampled = f"{what}, |tau_dot| <= {float(_rates(t, tau)) if tau.size else 0.0:.4g} (sampled)"
    if rate.is_any:
        items.append(_item("delay_rate", True, f"{what}: any rate is covered"))
    elif not meta.get("delay_rate_bounded", True):
        items.append(_item("delay_rate", False, f"{what} (its jumps): only an any-rate certificate covers it"))
    elif rate.is_grad:
        ok = kind == "PlantDelay" or (kind == "ConstantDelay" and float(cov.get("tau_dot_max") or 0.0) == 0.0)
        items.append(_item("delay_rate", ok, sampled + ("" if ok else ": a grad certificate covers the plant's "
                                                        "tau(rho_bar(t)) only")))
    else:
        tau_rate = float(_rates(t, tau)) if tau.size else 0.0
        items.append(_item("delay_rate", kind in ("PlantDelay", "ConstantDelay") and _le(tau_rate, float(rate.bound)),
                           sampled))
    return items


def _mismatch_item(meta: dict, cov: dict) -> dict:
    """Per-agent offsets (MATH 9.3): within the certified mismatch, the controllers on the certified rho."""
    names = list(cov["params"])
    mis = [float(v) for v in meta.get("mismatch_max") or [0.0] * len(names)]
    if not any(mis):
        return _item("mismatch", True, "none (one common rho)")
    ctrl_rho = str(meta.get("controller_rho", "own"))
    ok = all(_le(m, float(d)) for m, d in zip(mis, cov["mismatch"])) and ctrl_rho == cov["controller_rho"]
    return _item("mismatch", ok, ", ".join(f"|{n}_i - {n}_bar| <= {m:.4g}" for n, m in zip(names, mis))
                 + f", controllers on {'their own rho_i' if ctrl_rho == 'own' else 'rho_bar'}")


def _network_items(meta: dict, cov: dict) -> list[dict]:
    """eigenvalues (the run's patterns in the certified range), hold and model error (the network runs
    continuous-time controllers on exact LPV plants: a hold of 0 lies in every certified [0, T_c), an
    error of 0 within every bound) and region (a whole-box certificate)."""
    eig = meta.get("pattern_eigenvalues")
    lam = [float(v) for v in cov["lam_range"]]
    if eig is None:
        items = [_item("eigenvalues", False, "the run did not record its pattern eigenvalues")]
    else:
        e0, e1 = float(eig[0]), float(eig[1])
        items = [_item("eigenvalues", _le(lam[0], e0) and _le(e1, lam[1]),
                       f"N = {meta.get('N')}, pattern eigenvalues in [{e0:.4g}, {e1:.4g}]")]
    hold = float(cov.get("hold") or 0.0)
    items.append(_item("hold", True, "continuous-time controllers"
                       + (f" (a hold of 0, inside the certified [0, {hold:g}) s)" if hold else "")))
    items.append(_item("model_error", True, "none (the plants are their LPV model)"))
    region = str(cov.get("region", ""))
    items.append(_item("region", region == "whole box", f"the certificate holds on the {region}" + (
        "" if region == "whole box" else ": a grid certificate says nothing of a time-varying schedule")))
    return items


def run_coverage(res, ctrl) -> dict[str, Any]:
    """The run ``res`` (SimResult) against ``ctrl``'s recorded certificate.

    Returns {"certified": bool (a passed certificate with its coverage is recorded), "why": str
    (when not), "gamma": the certified gamma or None, "record": where it comes from
    (:func:`lpvctrl.model.controller.record_note`), "covers": the coverage's lines, "coverage": its
    region, tau_bar, lam_range, delay_rate and hold, "items": a list of {"name", "inside", "run"}
    (box, rates, delay, delay_rate, mismatch, eigenvalues, hold, model_error, region), "inside":
    every item inside, "left": the names of those outside, "zero_initial": bool, "gain":
    ||z||/||w|| or None (w = 0), "bounded": the certificate bounds this run's gain (inside and
    from a zero initial state), "exceeds": bounded and gain > gamma (a counterexample to the
    certificate)}. JSON-able.
    """
    from lpvctrl.model.controller import record_note

    meta = dict(res.meta)
    cov, gamma, why = _certificate(ctrl)
    gain = float(res.gain) if res.w_l2 > 0 else None
    zero_init = meta.get("initial") == "zero"
    out: dict[str, Any] = {"certified": cov is not None, "why": why, "gamma": gamma, "record": record_note(ctrl),
                           "covers": [], "items": [], "inside": False, "left": [], "zero_initial": zero_init,
                           "gain": gain, "bounded": False, "exceeds": False}
    if cov is None:
        return out
    out["covers"] = cov.pop("_lines")
    out["coverage"] = {k: cov[k] for k in ("region", "tau_bar", "lam_range", "delay_rate", "hold")}
    t = np.asarray(res.t, float)
    rb = np.asarray(res.rho_common, float).reshape(t.size, -1)
    tau = np.asarray(res.tau, float).reshape(-1)
    items = (_schedule_items(t, rb, meta, cov) + _delay_items(t, tau, meta, cov) + [_mismatch_item(meta, cov)]
             + _network_items(meta, cov))
    out["items"] = items
    out["left"] = [i["name"] for i in items if not i["inside"]]
    out["inside"] = not out["left"]
    out["bounded"] = bool(out["inside"] and zero_init and gamma is not None)
    out["exceeds"] = bool(out["bounded"] and gain is not None and gain > gamma)
    return out


def coverage_lines(cv: dict[str, Any]) -> list[str]:
    """Human-readable lines of :func:`run_coverage`'s result (4 significant digits)."""
    if not cv["certified"]:
        return [f"certificate: none ({cv['why']}): no gamma covers this run (lpvctrl synth designs a certified "
                "controller; lpvctrl certify checks a controller file)"]
    lines = [f"certificate: gamma {cv['gamma']:.4g}, {cv['record']}",
             "  covers: " + "\n          ".join(cv["covers"])]
    if cv["inside"]:
        lines.append("this run: inside the certificate: " + "; ".join(f"{i['name']}: {i['run']}" for i in cv["items"]))
    else:
        lines.append("this run: OUTSIDE the certificate: " + "; ".join(
            f"{i['name']}: {i['run']}" for i in cv["items"] if not i["inside"]))
    g = cv["gain"]
    if g is None:
        lines.append("gain: w = 0, nothing to compare with gamma")
    elif cv["exceeds"]:
        lines.append(f"gain: ||z||/||w|| = {g:.4g} > gamma {cv['gamma']:.4g}: a run inside the certificate "
                     "exceeds its gamma (a counterexample)")
    elif cv["bounded"]:
        lines.append(f"gain: ||z||/||w|| = {g:.4g} <= gamma {cv['gamma']:.4g}")
    else:
        why = "the initial state is not zero (gamma bounds the gain from rest)" if cv["inside"] else \
            "the run is outside the certificate"
        lines.append(f"gain: ||z||/||w|| = {g:.4g}, not bounded by gamma {cv['gamma']:.4g}: {why}")
    return lines


def coverage_summary(cv: dict[str, Any]) -> str:
    """One line of :func:`run_coverage`'s result for a figure or a table: what the certificate
    covers in short, whether the run stayed inside, and what gamma says of its gain."""
    if not cv["certified"]:
        return f"no certificate ({cv['why']}): no gamma covers this run"
    c = cv.get("coverage") or {}
    covers = (f"certified gamma {cv['gamma']:.4g} on the {c.get('region', 'box')}, "
              f"tau <= {c.get('tau_bar', float('nan')):g} s, "
              f"eigenvalues in [{c['lam_range'][0]:g}, {c['lam_range'][1]:g}] (any N, any switching)"
              if c else f"certified gamma {cv['gamma']:.4g}")
    if not cv["inside"]:
        return f"{covers}; this run OUTSIDE it ({', '.join(cv['left'])})"
    if cv["bounded"]:
        g = cv["gain"]
        tail = "w = 0" if g is None else (f"||z||/||w|| = {g:.4g} > gamma: a counterexample" if cv["exceeds"]
                                          else f"||z||/||w|| = {g:.4g} <= gamma")
        return f"{covers}; this run inside it, from rest: {tail}"
    return f"{covers}; this run inside it (not from rest: gamma bounds the gain from a zero initial state)"
