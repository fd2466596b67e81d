"""The neighbour exchange of the physics loop: sampled, delayed, lossy, on the control grid.

The vocabulary is the network simulator's :class:`lpvctrl.signals.SampledExchange` (period h_s,
transport delay, packet loss P with at most K losses in a row, jitter J, seed); this module
runs the same rounds inside the MuJoCo loop, where the controller states to send are only known
as the run goes:

* every h_s seconds (a multiple of the control period, checked) every agent broadcasts its
  controller state x_k,i; round k is sent at s_k = k h_s;
* round k arrives at a_k = s_k + tau_c + j_k: tau_c is the profile's constant ``transport``
  (or, with ``transport=None``, the plant's tau(rho_bar) at the send time), j_k its jitter;
* a lost round is lost for the whole network (the profile's draws), so every link, and the
  agent's own delayed term, carry the same round: one common delay, the network stays
  decomposable (MATH §3, §9.1);
* at control tick t the receiver uses the newest round arrived by t (never a stale one that
  arrives late), and holds it over the control period.

The age of the sample in use is therefore a sawtooth: at tick t it is t - s_k(t) and it keeps
growing while the controller holds its output, up to t + T_c - s_k(t) just before the next tick.
That supremum, :attr:`PhysicsExchange.last_age_sup`, is the delay the certificate must cover:

    age_sup <= max tau_c + J + (K + 1) h_s + T_c        (:func:`tau_bar_physics`)

(MATH §9.1's tau_bar_eff plus the control period: an arrival is only seen at the next tick,
and what it feeds is held for one period). Its rate is 1 between uses with downward jumps, so
only a certificate for any delay rate (Q = 0, MATH §9.1) covers it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

import lpvctrl

__all__ = ["DEFAULT_PERIOD", "exchange_profile", "default_exchange", "tau_bar_physics", "PhysicsExchange",
           "ContinuousExchange"]

#: the physics runs' default exchange period h_s (s): 20 Hz rounds on a 100 Hz control loop
DEFAULT_PERIOD = 0.05


def exchange_profile(period: float, transport: float | None = 0.0, packet_loss: float = 0.0,
                     max_losses: int = 0, jitter: float = 0.0, seed=0):
    """An ``lpvctrl.signals.SampledExchange`` (the one vocabulary for sampled exchange)."""
    return lpvctrl.signals.SampledExchange(period=period, transport=transport, packet_loss=packet_loss,
                                           max_losses=max_losses, jitter=jitter, seed=seed)


def default_exchange(seed=0):
    """The default exchange of the physical runs: a round every :data:`DEFAULT_PERIOD` s, the
    plant's tau(rho_bar) as transport, no loss, no jitter."""
    return exchange_profile(DEFAULT_PERIOD, None, seed=seed)


def tau_bar_physics(profile, control_dt: float, plant_delay=None) -> float:
    """The bound on the age of the neighbour sample in effect in the physics loop:
    ``profile.bound(plant_delay)`` (tau_bar_eff of MATH §9.1) + one control period."""
    return float(profile.bound(plant_delay)) + float(control_dt)


@dataclass
class _Round:
    send: float
    arrival: float
    delivered: bool
    x: np.ndarray


class PhysicsExchange:
    """Sample-and-hold exchange of ``(N, dim)`` controller states driven tick by tick.

    profile: an ``lpvctrl.signals.SampledExchange``; control_dt: the control period T_c (the
    exchange period must be a positive integer multiple of it); seconds: the run's horizon (the
    loss and jitter draws are taken for its rounds at construction); x0: the initial history
    (held as round -1, sent at -h_s, as the network simulator does).

    :meth:`step` (t, x, tau_c) is called once per control tick, in order: it sends a round if t
    is a send instant (tau_c: its transport delay when the profile's transport is None) and
    returns the newest delivered controller states (N, dim) and their age at t.
    """

    def __init__(self, profile, control_dt: float, seconds: float, n_agents: int, dim: int, x0=None):
        self.profile = profile
        self.control_dt = float(control_dt)
        ratio = profile.period / self.control_dt
        self.stride = int(round(ratio))
        if self.stride < 1 or abs(ratio - self.stride) > 1e-9 * max(1.0, ratio):
            raise ValueError(f"exchange.period: expected a positive integer multiple of the control period "
                             f"{self.control_dt} s, got {profile.period} s")
        # the same draws (losses, jitter: streams independent of the transport) with no transport;
        # the physics adds the transport of each round when it is sent
        send, arr, ok = dataclasses.replace(profile, transport=0.0).rounds(float(seconds) + profile.period)
        base = 0.0 if profile.transport is None else float(profile.transport)
        self._jitter = arr - send
        self._delivered = ok
        self._transport = None if profile.transport is None else base
        x0 = np.zeros((n_agents, dim)) if x0 is None else np.asarray(x0, dtype=float).reshape(n_agents, dim)
        self._held = _Round(-profile.period, -np.inf, True, x0.copy())
        self._pending: list[_Round] = []
        self._tick = 0
        self.sent = 0
        self.lost = 0
        self.last_age = float("nan")

    @property
    def last_age_sup(self) -> float:
        """Supremum of the age over the control period that follows the last tick."""
        return self.last_age + self.control_dt

    def step(self, t: float, x: np.ndarray, tau_c: float | None = None) -> tuple[np.ndarray, float]:
        """Send (if t is a send instant), receive, and return (x of the held round, its age at t)."""
        if self._tick % self.stride == 0:
            k = self._tick // self.stride
            if k >= self._delivered.size:
                raise ValueError(f"exchange: round {k} at t = {t:.4g} s is past the horizon the draws were made for")
            tc = self._transport if self._transport is not None else tau_c
            if tc is None or not (tc >= 0 and math.isfinite(tc)):
                raise ValueError(f"exchange: round {k} needs a finite transport delay >= 0, got {tc!r}")
            ok = bool(self._delivered[k])
            self.sent += 1
            self.lost += not ok
            if ok:
                self._pending.append(_Round(k * self.profile.period, k * self.profile.period + tc + self._jitter[k],
                                            True, np.array(x, dtype=float, copy=True)))
        self._tick += 1
        tol = 1e-9 * self.control_dt
        arrived = [r for r in self._pending if r.arrival <= t + tol]
        if arrived:
            newest = max(arrived, key=lambda r: r.send)
            if newest.send > self._held.send:
                self._held = newest
            # anything sent before the held round can never be used again
            self._pending = [r for r in self._pending if r.arrival > t + tol and r.send > self._held.send]
        self.last_age = float(t - self._held.send)
        return self._held.x, self.last_age

    def as_dict(self) -> dict:
        d = dict(self.profile.as_dict())
        d.update(rounds_sent=self.sent, rounds_lost=self.lost, control_dt=self.control_dt)
        return d


class ContinuousExchange:
    """The idealised exchange the first-round runs used: x_k,j(t - tau(rho(t))) interpolated
    from the history buffer at every tick (no sampling, no loss); kept for the paper's figures.
    Its age is tau(rho(t)) at each tick, held for one control period in the loop."""

    def __init__(self, control_dt: float, n_agents: int, dim: int, tau_bar: float):
        self.control_dt = float(control_dt)
        self.buf = lpvctrl.DelayBuffer(n_agents, dim, history=tau_bar + 4 * control_dt, dt=control_dt)
        self.buf.set_history(np.zeros((n_agents, dim)))
        self.last_age = float("nan")

    @property
    def last_age_sup(self) -> float:
        return self.last_age + self.control_dt

    def step(self, t: float, x: np.ndarray, tau_c: float | None = None) -> tuple[np.ndarray, float]:
        self.buf.push(t, x)
        self.last_age = float(tau_c)
        return self.buf.at(t - tau_c), self.last_age

    def as_dict(self) -> dict:
        return {"kind": "continuous", "description": "x_k(t - tau(rho(t))) interpolated at every tick",
                "control_dt": self.control_dt}
