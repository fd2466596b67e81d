"""The project's one history buffer for delayed states, with interpolation.

Used by the network simulator (:mod:`lpvctrl.netsim`) and by the physics closed loop in
``sim/``. One buffer holds the recent past of ``n_agents`` vectors of length ``dim``:

    x(t_k) : (n_agents, dim)  pushed at strictly increasing times t_k

and answers ``x(t)`` for any ``t`` inside the kept window by piecewise-polynomial
interpolation whose order matches a fourth-order integrator:

* **cubic Hermite** on the bracketing interval [t_k, t_{k+1}] when derivatives were pushed
  (local error O(h^4), needs only the two bracketing samples);
* **cubic Lagrange** on four neighbouring samples otherwise (local error O(h^4)); the stencil
  is shifted to stay inside the pushed samples, and with fewer than four samples the degree
  drops to what is available (only during the first three pushes).

Times at or before ``t0`` (the first push) come from the initial history set with
:meth:`DelayBuffer.set_history` (a constant or a function of t). The stencil never mixes
history values with pushed samples, so a kink of the solution at ``t0`` (usual for DDEs:
x' jumps at t0) does not spoil the order after ``t0``.

Memory is a fixed ring of ``ceil(history / dt) + margin`` samples; pushing more overwrites
the oldest. Asking for a time older than what is kept (and after ``t0``), or later than the
last push, raises a ``ValueError`` that says what was asked and what is kept. A caller that
knowingly needs a value slightly past the last push (a delay shorter than the step) passes
``extrapolate=`` the largest allowed overshoot; the last interval's polynomial is then
continued, which keeps O(h^4) accuracy for smooth solutions.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["DelayBuffer"]

_MARGIN = 8  # extra ring slots beyond history/dt: interpolation stencil plus rounding


def _as_pos_float(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a positive number, given {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name}: expected a positive finite number, given {value!r}")
    return v


class DelayBuffer:
    """Ring buffer of past states of ``n_agents`` agents, each a vector of length ``dim``.

    Parameters
    ----------
    n_agents, dim:
        Shape ``(n_agents, dim)`` of one sample.
    history:
        Longest look-back (seconds) that queries will need, e.g. the largest delay plus one
        step. Samples older than ``t_last - history`` may be overwritten.
    dt:
        Nominal spacing of pushes (seconds); with ``history`` it sizes the ring. Pushing
        faster than ``dt`` shortens the kept window (the error message then says so).

    Notes
    -----
    All pushes either carry derivatives or none do (fixed by the first push).
    """

    def __init__(self, n_agents: int, dim: int, history: float, dt: float):
        for name, v in (("n_agents", n_agents), ("dim", dim)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name}: expected a positive integer, given {v!r}")
        self.n_agents = int(n_agents)
        self.dim = int(dim)
        self.history = _as_pos_float("history", history)
        self.dt = _as_pos_float("dt", dt)
        self.capacity = int(math.ceil(self.history / self.dt)) + _MARGIN
        shape = (self.capacity, self.n_agents, self.dim)
        self._t = np.full(self.capacity, np.nan)
        self._t2 = np.full(2 * self.capacity, np.nan)  # times stored twice: window is a slice
        self._x = np.zeros(shape)
        self._dx: np.ndarray | None = None
        self._scratch = np.empty((self.n_agents, self.dim))
        self._count = 0  # total pushes so far
        self._t0: float | None = None
        self._hist_fn: Callable[[float], np.ndarray] | None = None
        self._hist_const: np.ndarray | None = None
        self._has_deriv: bool | None = None

    # ------------------------------------------------------------------ setup
    def set_history(self, history) -> None:
        """Initial history for t <= t0 (t0 = time of the first push).

        ``history`` is an array broadcastable to ``(n_agents, dim)`` (a constant history) or a
        callable ``fn(t) -> (n_agents, dim)``. Must be called before the first push.
        """
        if self._count:
            raise ValueError("history: must be set before the first push "
                             f"(already {self._count} pushes)")
        if callable(history):
            self._hist_fn = history
            self._hist_const = None
        else:
            arr = np.asarray(history, dtype=float)
            try:
                arr = np.broadcast_to(arr, (self.n_agents, self.dim)).copy()
            except ValueError:
                raise ValueError(f"history: expected an array broadcastable to "
                                 f"({self.n_agents}, {self.dim}), given shape {arr.shape}") from None
            self._hist_const = arr
            self._hist_fn = None

    # ------------------------------------------------------------------ push
    def push(self, t: float, X, dX=None) -> None:
        """Append the sample X: (n_agents, dim) at time t (> previous t); dX its derivative."""
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t: expected a finite time, given {t!r}")
        if self._count and t <= self.t_last:
            raise ValueError(f"t: pushes must be at strictly increasing times; "
                             f"given {t!r} after last push at {self.t_last!r}")
        X = np.asarray(X, dtype=float)
        if X.shape != (self.n_agents, self.dim):
            raise ValueError(f"X: expected shape ({self.n_agents}, {self.dim}), given {X.shape}")
        has = dX is not None
        if self._has_deriv is None:
            self._has_deriv = has
            if has:
                self._dx = np.zeros_like(self._x)
        elif has != self._has_deriv:
            raise ValueError("dX: either every push carries derivatives or none does; "
                             f"this buffer was started {'with' if self._has_deriv else 'without'}")
        k = self._count % self.capacity
        self._t[k] = t
        self._t2[k] = t
        self._t2[k + self.capacity] = t
        self._x[k] = X
        if has:
            dX = np.asarray(dX, dtype=float)
            if dX.shape != X.shape:
                raise ValueError(f"dX: expected shape {X.shape}, given {dX.shape}")
            self._dx[k] = dX
        if self._count == 0:
            self._t0 = t
        self._count += 1

    # ------------------------------------------------------------------ info
    @property
    def t0(self) -> float | None:
        """Time of the first push (end of the initial history), None before it."""
        return self._t0

    @property
    def t_last(self) -> float:
        """Time of the latest push."""
        if not self._count:
            raise ValueError("buffer: no sample pushed yet")
        return float(self._t[(self._count - 1) % self.capacity])

    @property
    def n_kept(self) -> int:
        return min(self._count, self.capacity)

    @property
    def t_oldest(self) -> float:
        """Oldest pushed time still kept."""
        if not self._count:
            raise ValueError("buffer: no sample pushed yet")
        return float(self._t[(self._count - self.n_kept) % self.capacity])

    def _phys(self, logical):
        """Physical ring index of logical index (0 = oldest kept)."""
        return (self._count - self.n_kept + logical) % self.capacity

    def _history_value(self, t: float, rows) -> np.ndarray:
        if self._hist_fn is not None:
            v = np.asarray(self._hist_fn(t), dtype=float)
            if v.shape != (self.n_agents, self.dim):
                raise ValueError(f"history: fn(t) must return shape ({self.n_agents}, {self.dim}),"
                                 f" returned {v.shape}")
            return v if rows is None else v[rows]
        if self._hist_const is not None:
            return self._hist_const.copy() if rows is None else self._hist_const[rows]
        return None

    def _kept_text(self) -> str:
        h = ("no initial history" if self._hist_fn is None and self._hist_const is None
             else f"initial history for t <= {self._t0!r}")
        if not self._count:
            return f"nothing pushed yet ({h})"
        return f"samples kept for t in [{self.t_oldest!r}, {self.t_last!r}] ({h})"

    # ------------------------------------------------------------------ query
    def at(self, t_query: float, *, extrapolate: float = 0.0) -> np.ndarray:
        """Interpolated state at ``t_query``: (n_agents, dim)."""
        return self._query(float(t_query), None, extrapolate)

    def at_rows(self, t_query: float, rows, *, extrapolate: float = 0.0) -> np.ndarray:
        """Interpolated state of the agents ``rows`` (index array, len R) at t_query: (R, dim)."""
        rows = np.asarray(rows, dtype=np.intp)
        if rows.ndim != 1 or (rows.size and (rows.min() < -self.n_agents or rows.max() >= self.n_agents)):
            raise ValueError(f"rows: expected a 1-D index array into {self.n_agents} agents, given {rows!r}")
        return self._query(float(t_query), rows, extrapolate)

    def _query(self, t: float, rows, extrapolate: float) -> np.ndarray:
        if not math.isfinite(t):
            raise ValueError(f"t_query: expected a finite time, given {t!r}")
        if self._count == 0 or t < self._t0:
            v = self._history_value(t, rows)
            if v is None:
                raise ValueError(f"t_query: asked for t = {t!r}, before any data; {self._kept_text()}")
            return v
        n = self.n_kept
        t_last = self.t_last
        tol = 1e-12 * max(1.0, abs(t_last))
        if t > t_last + tol + extrapolate:
            raise ValueError(f"t_query: asked for t = {t!r}, later than the last push; "
                             f"{self._kept_text()}"
                             + (f", extrapolation allowed up to {extrapolate!r}" if extrapolate else ""))
        t_old = self.t_oldest
        if t < t_old - tol:
            raise ValueError(f"t_query: asked for t = {t!r}, older than the kept history; "
                             f"{self._kept_text()} (history={self.history!r}, dt={self.dt!r}, "
                             f"capacity={self.capacity} samples)")
        if n == 1:
            x = self._x[self._phys(0)]
            if self._has_deriv:
                x = x + (t - t_last) * self._dx[self._phys(0)]
            else:
                x = x.copy()
            return x if rows is None else x[rows]
        # logical times (oldest first) as a contiguous view of the doubled time ring
        start = (self._count - n) % self.capacity
        times = self._t2[start:start + n]
        k = int(np.searchsorted(times, t, side="right")) - 1  # times[k] <= t < times[k+1]
        k = min(max(k, 0), n - 2)
        if self._has_deriv:
            i0, i1 = (start + k) % self.capacity, (start + k + 1) % self.capacity
            ta, tb = times[k], times[k + 1]
            h = tb - ta
            s = (t - ta) / h
            h00 = (1 + 2 * s) * (1 - s) ** 2
            h10 = s * (1 - s) ** 2
            h01 = s * s * (3 - 2 * s)
            h11 = s * s * (s - 1)
            if rows is None:  # fused: one fresh result, one reused scratch array
                out = np.multiply(self._x[i0], h00)
                tmp = self._scratch
                for arr, c in ((self._x[i1], h01), (self._dx[i0], h * h10), (self._dx[i1], h * h11)):
                    np.multiply(arr, c, out=tmp)
                    out += tmp
                return out
            return (h00 * self._x[i0, rows] + h01 * self._x[i1, rows]
                    + h * (h10 * self._dx[i0, rows] + h11 * self._dx[i1, rows]))
        # cubic Lagrange on (up to) 4 samples k-1..k+2, shifted inside [0, n)
        m = min(4, n)
        lo = min(max(k - 1, 0), n - m)
        nodes = times[lo:lo + m]
        w = np.ones(m)
        for a in range(m):
            for b in range(m):
                if a != b:
                    w[a] *= (t - nodes[b]) / (nodes[a] - nodes[b])
        sel = (start + np.arange(lo, lo + m)) % self.capacity
        data = self._x[sel] if rows is None else self._x[sel][:, rows]
        return np.tensordot(w, data, axes=1)
