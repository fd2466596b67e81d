"""The envelope monitor: is a physics run inside what its controller's certificate covers?

A certificate (MATH §3, §9) covers a closed loop whose controllers all schedule on one common
trajectory rho_bar(t) in the box with |rho_bar'| <= rate (``inf`` allowed, MATH §9.2), whose
plants run on rho_i(t) = rho_bar(t) + delta_i(t) with |delta_ij| <= delta_bar_j (MATH §9.3; no
rate bound on delta), with one delay tau(t) <= tau_bar shared by every link whose rate is
bounded or "any" (MATH §9.1), and pattern eigenvalues in the design range (any N, any
switching in the family). The monitor checks exactly these, per control period:

==========================  =====================================================================
bound name                  measured quantity (max over agents) and its certified bound
==========================  =====================================================================
``rho_bar[p]``              the common scheduling signal the controllers use: in [lower, upper]
``rho_bar_rate[p]``         |d rho_bar / dt| (backward difference over T_c) <= rate (inf: always)
``rho[p]``                  each plant's own rho_i: in [lower - delta_bar, upper + delta_bar]
``rho_rate[p]``             |d rho_i / dt| <= rate when delta_bar = 0; unbounded (inf) otherwise
``mismatch[p]``             |rho_i - rho_bar| <= delta_bar (plant side)
``controller_mismatch[p]``  |rho_c,i - rho_bar| for the controller's schedule: <= delta_bar when the
                            certificate covers mismatch in the controller too, else 0
``age``                     the age of the neighbour sample in effect, transport + hold (its
                            supremum over the control period), <= tau_bar
``age_rate``                d age / dt (slope 1 between samples): <= the certified delay-rate
                            bound, or inf when the certificate covers any delay rate
``actuator_demand``         max |ctrl| / ctrlrange over the range-limited MuJoCo actuators: <= 1
                            (beyond it the actuator saturates and the applied input is no longer the
                            controller's u: outside the LPV model; absent without such actuators)
``actuator_time_constant``  the rig's slowest velocity servo (joint inertia / servo gain): <= the
                            first-order lag the plant models (absent when it models none)
``control_period``          the run's control period T_c, the hold of u: <= the hold the certificate
                            covers (absent when it covers none: then ``not_covered`` lists the hold)
``model_error_region[k]``   with a certificate that covers a model error (``model_error`` of the
                            coverage, its size measured by ``sim.fidelity`` over a state region):
                            each quantity k of that region (the scenario's ``region_values``), <= its
                            bound: outside it the measured size says nothing
==========================  =====================================================================

rho_bar: each scenario defines it (its ``signals``); for the physical controllers it is the
formation's commanded value (the orbit rate Omega for the unicycle, the trim airspeed for the
VTOL), known to every agent without communication, so it is exactly common.

The run's JSON carries :meth:`EnvelopeMonitor.report` as ``envelope`` (``inside``,
``fraction_inside``, per quantity the measured maximum, the bound, whether and when it was
left worst, and ``certificate``: the coverage and gamma) and the per-period series
(:meth:`EnvelopeMonitor.series`: ``inside`` (T,) bool, ``violations`` (T, q) bool with
``names`` (q,)).
"""

from __future__ import annotations

import math

import numpy as np

from lpvctrl.model.controller import record_note

__all__ = ["coverage_of", "EnvelopeMonitor", "INF"]

INF = float("inf")


def _num(v):
    """A JSON-safe number: inf -> "inf"."""
    if v is None:
        return None
    v = float(v)
    return "inf" if math.isinf(v) and v > 0 else ("-inf" if math.isinf(v) else v)


def _as_float(v) -> float:
    return INF if (isinstance(v, str) and v.strip().lower() in ("inf", "any")) else float(v)


def coverage_of(ctrl, plant) -> dict:
    """What ``ctrl``'s certificate covers, as one dict:

    ``box`` {names, lower, upper}; ``rate`` (s,) (inf allowed); ``tau_bar``; ``delay_rate``
    (inf for "any", else sup |tau'|); ``mismatch`` (s,) delta_bar; ``mismatch_in`` ("plant":
    the controllers run on rho_bar, or "plant and controller"); ``hold`` (s: the controllers'
    zero-order hold of u the certificate covers, 0: none); ``model_error`` (size, on, rows, how,
    region: the model error the certificate covers, or None); ``lam_range``; ``network``;
    ``gamma`` (certified), ``source`` and ``record`` (the certificate's own record), ``checked``
    (:func:`lpvctrl.model.controller.record_note`: "certified in this run" or "recorded ..., not
    re-checked").

    Read from the certificate's coverage record (``lpvctrl`` Coverage: ``ctrl.info["certificate"]
    ["coverage"]``) when there is one, else derived from the plant file it was certified on (the
    first-round certificate: rate bounds and tau' < 1 as in the plant, no mismatch).
    """
    info = dict(getattr(ctrl, "info", {}) or {})
    cert = info.get("certificate") or {}
    # the certificate's own record first (sim.closedloop.physical_controller may replace the
    # synthesis certificate by one that covers more), then the controller's
    cov = ((cert.get("coverage") if isinstance(cert, dict) else None) or info.get("coverage")
           or getattr(ctrl, "coverage", None))
    if cov is not None and not isinstance(cov, dict):
        cov = cov.to_dict() if hasattr(cov, "to_dict") else dict(vars(cov))
    box = plant.box
    s = box.s
    gamma = cert.get("gamma_certified") if isinstance(cert, dict) else None
    if gamma is None:
        gamma = ctrl.gamma
    out = {
        "box": {"names": list(box.names), "lower": box.lower.tolist(), "upper": box.upper.tolist()},
        "rate": [float(r) for r in box.rate],
        "tau_bar": float(plant.delay.tau_bar),
        "delay_rate": float(np.abs(plant.delay.grad) @ box.rate) if np.all(np.isfinite(box.rate)) else INF,
        "mismatch": [0.0] * s,
        "mismatch_in": "plant and controller",
        "lam_range": [float(x) for x in plant.lam_range],
        "network": "any N, any switching in the family (pattern eigenvalues in lam_range)",
        "gamma": None if gamma is None else float(gamma),
        "hold": 0.0,
        "model_error": None,
        "source": "plant file (the certificate records no coverage)" if cov is None else "certificate coverage",
        "plant": plant.name,
        # whether what is printed as certified was checked here or is only read from a record
        "checked": record_note(ctrl) if gamma is not None else "no certified gamma",
    }
    if cov:
        out["record"] = cov
        if cov.get("params") is not None:  # lpvctrl's Coverage record
            out["box"] = {"names": list(cov["params"]), "lower": list(cov["lower"]), "upper": list(cov["upper"])}
        elif cov.get("box") is not None:
            out["box"] = cov["box"]
        if cov.get("lam_range") is not None:
            out["lam_range"] = list(cov["lam_range"])
        if cov.get("family") or cov.get("network"):
            out["network"] = cov.get("family") or cov.get("network")
        if cov.get("region"):
            out["region"] = cov["region"]
        if cov.get("rate") is not None:
            out["rate"] = [_as_float(r) for r in cov["rate"]]
        if cov.get("tau_bar") is not None:
            out["tau_bar"] = float(cov["tau_bar"])
        dr = cov.get("delay_rate")
        if dr == "grad":
            out["delay_rate"] = float(cov.get("tau_dot_max") or 0.0)
        elif dr is not None:
            out["delay_rate"] = _as_float(dr)
        if cov.get("mismatch") is not None:
            m = cov["mismatch"]
            out["mismatch"] = [float(x) for x in (m if np.ndim(m) else [m] * s)]
        if cov.get("hold") is not None:
            out["hold"] = float(cov["hold"])
        if cov.get("model_error"):
            out["model_error"] = dict(cov["model_error"])
        if cov.get("controller_rho") is not None:
            out["mismatch_in"] = "plant" if cov["controller_rho"] == "common" else "plant and controller"
        elif cov.get("mismatch_in") is not None:
            out["mismatch_in"] = cov["mismatch_in"]
    return out


class EnvelopeMonitor:
    """Per control period checks of a run against a coverage dict (:func:`coverage_of`).

    update(t, rho_plant (N, s), rho_ctrl (N, s), rho_bar (s,), age) once per control period,
    in order; ``age`` is the supremum over the period of the age of the neighbour sample in
    effect (s). report() and series() at the end.
    """

    def __init__(self, coverage: dict, control_dt: float, extra: dict | None = None):
        self.cov = coverage
        self.dt = float(control_dt)
        b = coverage["box"]
        self.pnames = list(b["names"])
        self.lo = np.asarray(b["lower"], float)
        self.hi = np.asarray(b["upper"], float)
        self.rate = np.asarray([_as_float(r) for r in coverage["rate"]], float)
        self.dbar = np.asarray(coverage.get("mismatch") or [0.0] * len(self.pnames), float)
        self.ctrl_dbar = self.dbar if coverage.get("mismatch_in", "plant and controller") != "plant" else np.zeros_like(self.dbar)
        self.tau_bar = float(coverage["tau_bar"])
        self.delay_rate = _as_float(coverage["delay_rate"])
        p = self.pnames
        self.names = ([f"rho_bar[{n}]" for n in p] + [f"rho_bar_rate[{n}]" for n in p] + [f"rho[{n}]" for n in p]
                      + [f"rho_rate[{n}]" for n in p] + [f"mismatch[{n}]" for n in p]
                      + [f"controller_mismatch[{n}]" for n in p] + ["age", "age_rate"])
        #: extra one-sided bounds {name: upper bound} checked on values given to update()
        self.extra = dict(extra or {})
        self.names += list(self.extra)
        self._t: list[float] = []
        self._val: list[np.ndarray] = []  # measured values, one per name (excess is val - bound)
        self._rho: list[np.ndarray] = []
        self._rho_bar: list[np.ndarray] = []
        self._age: list[float] = []
        self._last = None

    # bounds in the order of self.names: (lower, upper) per name for the value recorded
    def _bounds(self):
        s = len(self.pnames)
        rho_rate_bound = np.where(self.dbar > 0, INF, self.rate)
        e = len(self.extra)
        lo = np.concatenate([self.lo, np.full(s, -INF), self.lo - self.dbar, np.full(s, -INF), np.full(s, -INF),
                             np.full(s, -INF), [-INF, -INF], np.full(e, -INF)])
        hi = np.concatenate([self.hi, self.rate, self.hi + self.dbar, rho_rate_bound, self.dbar, self.ctrl_dbar,
                             [self.tau_bar, self.delay_rate], [float(b) for b in self.extra.values()]])
        return lo, hi

    def update(self, t: float, rho_plant, rho_ctrl, rho_bar, age: float, extra: dict | None = None) -> None:
        rp = np.atleast_2d(np.asarray(rho_plant, float))
        rc = np.atleast_2d(np.asarray(rho_ctrl, float))
        rb = np.asarray(rho_bar, float).reshape(-1)
        if self._last is None:
            rb_rate = np.zeros_like(rb)
            rp_rate = np.zeros(rp.shape[1])
            age_rate = 0.0
        else:
            t0, rp0, rb0, a0 = self._last
            h = t - t0
            rb_rate = np.abs(rb - rb0) / h
            rp_rate = np.abs(rp - rp0).max(axis=0) / h
            age_rate = (age - a0) / h
        self._last = (t, rp.copy(), rb.copy(), float(age))
        # for the two-sided quantities keep the extreme that is further outside
        lo, hi = self.lo, self.hi
        rb_v = rb
        rp_lo, rp_hi = rp.min(axis=0), rp.max(axis=0)
        lo_p, hi_p = lo - self.dbar, hi + self.dbar
        rp_v = np.where((lo_p - rp_lo) > (rp_hi - hi_p), rp_lo, rp_hi)
        val = np.concatenate([rb_v, rb_rate, rp_v, rp_rate, np.abs(rp - rb).max(axis=0),
                              np.abs(rc - rb).max(axis=0), [age, age_rate],
                              [float((extra or {}).get(k, 0.0)) for k in self.extra]])
        self._t.append(float(t))
        self._val.append(val)
        self._rho.append(rp.copy())
        self._rho_bar.append(rb.copy())
        self._age.append(float(age))

    def _violations(self) -> np.ndarray:
        V = np.array(self._val)
        lo, hi = self._bounds()
        scale = 1e-9 * np.maximum(1.0, np.where(np.isfinite(hi), np.abs(hi), 1.0))
        return (V > hi + scale) | (V < lo - scale)

    def last_violations(self) -> np.ndarray:
        """(q,) bool: which bounds the latest period leaves (the last row of ``series()["violations"]``,
        without recomputing the whole history: for callers that need it every period)."""
        v = self._val[-1]
        c = getattr(self, "_last_bounds", None)
        if c is None or c[0] != len(v):  # the bounds are fixed for the run: computed once
            lo, hi = self._bounds()
            scale = 1e-9 * np.maximum(1.0, np.where(np.isfinite(hi), np.abs(hi), 1.0))
            c = self._last_bounds = (len(v), hi + scale, lo - scale)
        return (v > c[1]) | (v < c[2])

    def series(self) -> dict:
        """{"t": (T,), "inside": (T,) bool, "violations": (T, q) bool, "names": (q,)}"""
        viol = self._violations()
        return {"t": np.array(self._t), "inside": ~viol.any(axis=1), "violations": viol, "names": list(self.names),
                "rho": np.array(self._rho), "rho_bar": np.array(self._rho_bar), "age": np.array(self._age)}

    def report(self) -> dict:
        """The run's ``envelope`` object (JSON-safe)."""
        V = np.array(self._val)
        t = np.array(self._t)
        viol = self._violations()
        lo, hi = self._bounds()
        q = {}
        for k, name in enumerate(self.names):
            v = V[:, k]
            excess = np.maximum(v - hi[k], lo[k] - v)
            two_sided = np.isfinite(lo[k])
            bound = [float(lo[k]), _num(hi[k])] if two_sided else _num(hi[k])
            worst = int(np.argmax(excess)) if viol[:, k].any() else None
            q[name] = {
                "max": float(v.max()), "min": float(v.min()) if two_sided else None, "bound": bound,
                "inside": bool(not viol[:, k].any()), "fraction_inside": float(1 - viol[:, k].mean()),
                "t_worst_violation": None if worst is None else float(t[worst]),
                "worst_excess": None if worst is None else float(excess[worst]),
            }
        inside_t = ~viol.any(axis=1)
        left = [n for n in self.names if not q[n]["inside"]]
        cov = {k: (_num(v) if isinstance(v, float) else ([_num(x) for x in v] if k in ("rate", "mismatch") else v))
               for k, v in self.cov.items()}
        return {"inside": bool(inside_t.all()), "fraction_inside": float(inside_t.mean()), "samples": int(t.size),
                "left": left, "first_exit": float(t[np.argmax(~inside_t)]) if left else None,
                "quantities": q, "certificate": cov}

