"""The integrator of the networked closed loop (:mod:`lpvctrl.netsim.network`, "Integrator"):
fixed-step RK4 over the compiled :class:`lpvctrl.netsim.compiled.Network`, delayed values from
one :class:`lpvctrl.netsim.delaybuffer.DelayBuffer`.

:func:`simulate` checks its arguments,
samples the schedule, topology and delay on the stage grid (:func:`_delay_samples`), steps
(:func:`_rk4` with the right-hand side :class:`_Stages`), records (:class:`_Recorder`) and
returns a :class:`lpvctrl.netsim.result.SimResult` with its meta (:func:`_run_meta`)."""

from __future__ import annotations

import math
from contextlib import nullcontext
from typing import Any

import numpy as np

from lpvctrl.netsim.compiled import Network
from lpvctrl.options import ControllerRho
from lpvctrl.netsim.delaybuffer import DelayBuffer
from lpvctrl.netsim.result import SimResult
from lpvctrl.netsim.signals import (
    DelayProfile, Disturbance, PlantDelay, RhoOffsets, SampledExchange, Schedule, Switching,
)

__all__ = ["DivergenceError", "simulate", "default_step", "check_step"]

_NICE_STEPS = (0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 5e-4, 2e-4, 1e-4, 5e-5, 2e-5, 1e-5)


class DivergenceError(RuntimeError):
    """The run blew up; ``t`` is the time and ``agent`` the agent with the largest state."""

    def __init__(self, t: float, agent: int, value: float):
        self.t, self.agent, self.value = float(t), int(agent), float(value)
        super().__init__(f"simulation diverged at t = {t:.6g} s: agent {agent} has |state| = {value:.3g}; "
                         "nothing was written")


def default_step(net: Network) -> float:
    """Largest step in (0.05, 0.02, 0.01, ...) with h * r <= 0.5 (r = :meth:`Network.stiffness`)
    and h <= tau_bar / 8."""
    r = net.stiffness()
    tb = net.plant.delay.tau_bar
    for h in _NICE_STEPS:
        if h * r <= 0.5 and (tb <= 0 or h <= tb / 8):
            return h
    return _NICE_STEPS[-1]


def check_step(net: Network, h: float) -> None:
    """Raise ValueError if the step h does not resolve the delay buffer or is outside RK4's
    stability region for the fastest frozen closed-loop mode."""
    if not (isinstance(h, (int, float, np.floating)) and math.isfinite(h) and h > 0):
        raise ValueError(f"step: expected a positive step (s), given {h!r}")
    tb = net.plant.delay.tau_bar
    if tb > 0 and h > tb / 4:
        raise ValueError(f"step: h = {h} s does not resolve the delay buffer: expected h <= tau_bar / 4 = "
                         f"{tb / 4:.6g} s (at least 4 samples across the longest delay {tb} s)")
    r = net.stiffness()
    if h * r > 2.5:
        raise ValueError(f"step: h = {h} s is too large for the fastest closed-loop mode |eig| = {r:.4g} 1/s: "
                         f"expected h <= {2.5 / r:.4g} s (RK4 stability, h |eig| <= 2.5)")


def _history_fn(N, n, x0, xk0):
    def part(v, name):
        if v is None:
            return lambda t: np.zeros((N, n))
        if callable(v):
            def f(t):
                a = np.asarray(v(t), float)
                if a.shape != (N, n):
                    raise ValueError(f"{name}: history function must return ({N}, {n}), returned {a.shape}")
                return a
            return f
        a = np.asarray(v, float)
        try:
            a = np.broadcast_to(a, (N, n)).copy()
        except ValueError:
            raise ValueError(f"{name}: expected an array broadcastable to ({N}, {n}) or a function of t, "
                             f"given shape {a.shape}") from None
        return lambda t: a
    fx, fk = part(x0, "x0"), part(xk0, "xk0")
    return lambda t: np.concatenate([fx(t), fk(t)], axis=1)


def _offsets_plan(rho_offsets, N: int, s: int):
    """Normalise ``rho_offsets`` to (kind, object): None, ("held", RhoOffsets) or ("call", fn)."""
    if rho_offsets is None:
        return None, None
    if isinstance(rho_offsets, RhoOffsets):
        if rho_offsets.values.shape[1:] != (N, s):
            raise ValueError(f"rho_offsets: expected offsets of shape (K, {N}, {s}) (N agents, s parameters), "
                             f"given {rho_offsets.values.shape}")
        return "held", rho_offsets
    if callable(rho_offsets):
        def fn(t, _f=rho_offsets):
            a = np.asarray(_f(float(t)), float)
            if a.shape != (N, s):
                raise ValueError(f"rho_offsets: the function must return shape ({N}, {s}) (N agents, s parameters), "
                                 f"returned {a.shape} at t = {t:.6g}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"rho_offsets: the function returned a non-finite offset at t = {t:.6g}")
            return a
        return "call", fn
    a = np.asarray(rho_offsets, float)
    try:
        a = np.broadcast_to(a, (N, s))
    except ValueError:
        raise ValueError(f"rho_offsets: expected a RhoOffsets schedule, a function t -> ({N}, {s}) or an array "
                         f"broadcastable to ({N}, {s}), given shape {a.shape}") from None
    return "held", RhoOffsets(np.array([0.0]), a[None], f"constant offsets max |delta| = {np.abs(a).max(axis=0).tolist()}")


def _check_run(duration, record_every, controller_rho, delay) -> DelayProfile:
    """The arguments of :func:`simulate` that need no network; returns the delay profile."""
    if not (isinstance(duration, (int, float, np.floating)) and math.isfinite(duration) and duration >= 0):
        raise ValueError(f"duration: expected a non-negative number of seconds, given {duration!r}")
    if isinstance(record_every, bool) or not isinstance(record_every, (int, np.integer)) or record_every < 1:
        raise ValueError(f"record_every: expected a positive integer, given {record_every!r}")
    ControllerRho.parse(controller_rho)  # OptionError naming controller_rho
    profile = PlantDelay() if delay is None else delay
    if not isinstance(profile, DelayProfile):
        raise ValueError(f"delay: expected a delay profile (PlantDelay, ConstantDelay, FunctionDelay, "
                         f"SampledExchange), given {type(delay).__name__}")
    return profile


def _delay_samples(profile: DelayProfile, plant, schedule: Schedule, rho_all: np.ndarray, stage_t: np.ndarray,
                   t_grid: np.ndarray, h: float, t0: float):
    """(tau_all (2 n_steps + 1,), tau_left (n_steps,), tau_bound, tau_max): the delay at every stage
    (right-continuous) and its left limit at the step ends, checked to lie in [0, bound], then
    clipped at 0 (tau_max is taken before the clip)."""
    if isinstance(profile, PlantDelay):
        tau_all = np.asarray(plant.delay.tau(rho_all), float).reshape(-1)
        tau_left = tau_all[2::2]
    elif isinstance(profile, SampledExchange):
        # slope-1 sawtooth: read it eps = 1e-9 h after each stage (right value) and eps before
        # each step end (left limit) and shift back, so that an arrival computed a rounding
        # error away from a grid point (s_k + tau_c vs t0 + k h) is taken at that point
        eps = 1e-9 * h
        age = lambda tt: np.asarray(profile.age(tt, schedule=schedule, plant_delay=plant.delay, t0=t0), float)
        tau_all = age(stage_t + eps) - eps
        tau_left = age(t_grid[1:] - eps) + eps
    else:
        tau_all = np.asarray(profile.age(stage_t, schedule=schedule, plant_delay=plant.delay, t0=t0), float)
        tau_left = np.asarray(profile.age(t_grid[1:], schedule=schedule, plant_delay=plant.delay, t0=t0,
                                          side="left"), float)
    tau_bound = float(profile.bound(plant.delay))
    both = np.concatenate([tau_all, tau_left])
    tol = 1e-12 * max(1.0, tau_bound)
    for arr, times, side in ((tau_all, stage_t, ""), (tau_left, t_grid[1:], " (left limit)")):
        bad = (arr < -tol) | (arr > tau_bound + tol)
        if np.any(bad):
            k = int(np.argmax(bad))
            raise ValueError(f"delay: {profile.description} leaves [0, {tau_bound:.6g}] s: tau = {arr[k]:.6g} s "
                             f"at t = {times[k]:.6g} s{side}")
    tau_max = float(both.max()) if both.size else 0.0
    return np.clip(tau_all, 0.0, None), np.clip(tau_left, 0.0, None), tau_bound, tau_max


class _Stages:
    """The right-hand side at the stage times t0 + k2 h/2: the delayed state from the buffer, the
    disturbance, the per-agent offsets (held per step or a function of t), and the compiled
    common-rho map or the per-agent one (:meth:`Network.evaluate_agents`)."""

    def __init__(self, net: Network, buf: DelayBuffer, h: float, stage_t, t_grid, rho_all, mono_all, wfun,
                 off_kind, offsets, controller_rho: str):
        self.net, self.buf, self.h = net, buf, h
        self.stage_t, self.rho_all, self.mono_all, self.wfun = stage_t, rho_all, mono_all, wfun
        self.off_kind, self.offsets = off_kind, offsets
        self.common_ctrl = ControllerRho.parse(controller_rho) == ControllerRho.COMMON
        if off_kind == "held":
            self.piece_grid = offsets.piece(t_grid)
            self.mis_max = np.abs(offsets.values[np.unique(self.piece_grid)]).max(axis=(0, 1))
        else:
            self.piece_grid = None
            self.mis_max = np.zeros(net.plant.box.s)

    def W(self, t):
        if self.wfun is None:
            return None
        w = self.wfun(t)
        return w if np.any(w) else None

    def delta_of(self, k: int, k2: int):
        """Offsets (N, s) used by stage k2 of step k (None: none)."""
        if self.off_kind == "held":
            return self.offsets.values[self.piece_grid[k]]
        if self.off_kind == "call":
            d = self.offsets(self.stage_t[k2])
            self.mis_max = np.maximum(self.mis_max, np.abs(d).max(axis=0))
            return d
        return None

    def next_delta(self, k: int, de):
        """The offsets in force from step point k + 1 on (a held piece may change there)."""
        if self.off_kind == "held" and k + 1 < len(self.piece_grid) and self.piece_grid[k + 1] != self.piece_grid[k]:
            return self.offsets.values[self.piece_grid[k + 1]]
        return de

    def __call__(self, k2: int, Zs, sigma, full, tau, delta):
        """Stage at half-step index k2 (time t0 + k2 h/2) with delay tau and offsets delta."""
        t = self.stage_t[k2]
        Zd = self.buf.at(t - tau, extrapolate=self.h)
        if delta is None or not delta.any():
            return self.net.evaluate(self.rho_all[k2], sigma, Zs, Zd, self.W(t), full=full, mono=self.mono_all[k2])
        rp = self.rho_all[k2] + delta
        rc = self.rho_all[k2] if self.common_ctrl else rp
        return self.net.evaluate_agents(rp, rc, sigma, Zs, Zd, self.W(t), full=full)


class _Recorder:
    """The result arrays (every ``record_every``-th step point) and |z|^2, |w|^2 at every step point."""

    def __init__(self, net: Network, n_steps: int, record_every: int, rho_all: np.ndarray):
        N, n = net.N, net.n
        self.n, self.record_every, self.rows = n, record_every, net.rows
        self.rec_idx = np.arange(0, n_steps + 1, record_every)
        T = self.rec_idx.size
        shapes = {"x": (T, N, n), "xk": (T, N, n), "u": (T, N, net.nu), "y": (T, N, net.ny),
                  "z": (T, N, net.nz), "w": (T, N, net.nw)}
        self.out = {k: np.zeros(s) for k, s in shapes.items()}
        self.rho_rec = np.repeat(rho_all[2 * self.rec_idx][:, None, :], N, axis=1)  # (T, N, s)
        self.z2 = np.zeros(n_steps + 1)
        self.w2 = np.zeros(n_steps + 1)

    def record(self, k, Z, F, wt, delta):
        rows, out, n = self.rows, self.out, self.n
        self.z2[k] = float(np.sum(F[:, rows["z"]] ** 2))
        self.w2[k] = 0.0 if wt is None else float(np.sum(wt ** 2))
        if k % self.record_every == 0:
            r = k // self.record_every
            out["x"][r] = Z[:, :n]
            out["xk"][r] = Z[:, n:]
            out["u"][r] = F[:, rows["u"]]
            out["y"][r] = F[:, rows["y"]]
            out["z"][r] = F[:, rows["z"]]
            if wt is not None:
                out["w"][r] = wt
            if delta is not None:
                self.rho_rec[r] += delta

    def l2(self, h: float) -> tuple[float, float]:
        """(||z||_2, ||w||_2) over the run: the trapezoid rule on every step."""
        trap = lambda a: float(np.sqrt(max(0.0, h * (a.sum() - 0.5 * (a[0] + a[-1]))))) if a.size > 1 else 0.0
        return trap(self.z2), trap(self.w2)


def _rk4(f: _Stages, rec: _Recorder, Z: np.ndarray, sig_grid, t_grid, tau_all, tau_left, h: float,
         blowup: float, progress) -> None:
    """The classic RK4 steps over t_grid (module docstring, "Integrator"): sigma and held offsets
    at their step-start values, the derivative at each step's end pushed into the buffer with
    that step's topology, delay left limit and offsets, and recomputed from the new ones when they
    jump there. Raises DivergenceError when |state| passes ``blowup``."""
    n_steps = len(t_grid) - 1
    buf, dz = f.buf, f.net.rows["dZ"]
    t0 = t_grid[0]
    d0 = f.delta_of(0, 0)
    F = f(0, Z, int(sig_grid[0]), True, tau_all[0], d0)
    buf.push(t0, Z, F[:, dz])
    rec.record(0, Z, F, f.W(t0), d0)
    bar = None
    if progress:
        from lpvctrl.console import progress_bar
        bar = progress_bar(progress, n_steps, f"simulate N={f.net.N}", "step")
    for k in range(n_steps):
        sig = int(sig_grid[k])
        dm = f.delta_of(k, 2 * k + 1)
        de = f.delta_of(k, 2 * k + 2) if f.off_kind == "call" else dm
        k1 = F[:, dz]
        k2 = f(2 * k + 1, Z + (0.5 * h) * k1, sig, False, tau_all[2 * k + 1], dm)
        k3 = f(2 * k + 1, Z + (0.5 * h) * k2, sig, False, tau_all[2 * k + 1], dm)
        k4 = f(2 * k + 2, Z + h * k3, sig, False, tau_left[k], de)
        Z = Z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        # left derivative at t_{k+1} (this step's topology, delay left limit and offsets)
        F = f(2 * k + 2, Z, sig, True, tau_left[k], de)
        amax = np.abs(Z).max()
        if not np.isfinite(amax) or amax > blowup:
            bad = np.where(np.isfinite(Z), np.abs(Z), np.inf).max(axis=1)
            raise DivergenceError(t_grid[k + 1], int(np.argmax(bad)), float(bad.max()))
        buf.push(t_grid[k + 1], Z, F[:, dz])
        d_next = f.next_delta(k, de)
        if sig_grid[k + 1] != sig or tau_all[2 * k + 2] != tau_left[k] or d_next is not de:
            F = f(2 * k + 2, Z, int(sig_grid[k + 1]), True, tau_all[2 * k + 2], d_next)
        rec.record(k + 1, Z, F, f.W(t_grid[k + 1]), d_next)
        if bar is not None and (k + 1) % max(1, n_steps // 100) == 0:
            bar.update(max(1, n_steps // 100))
    if bar is not None:
        bar.close()


def _run_meta(net: Network, h: float, n_steps: int, record_every: int, t0: float, duration: float,
              schedule: Schedule, switching: Switching, disturbance, profile: DelayProfile, tau_bound: float,
              tau_max: float, stages: _Stages, controller_rho: str, rho_rec: np.ndarray) -> dict:
    """What a run file says about its run (JSON-able)."""
    plant, off_kind, offsets = net.plant, stages.off_kind, stages.offsets
    return {
        "plant": plant.name, "controller_plant": net.ctrl.plant_name,
        "controller_gamma": net.ctrl.gamma, "N": net.N, "n": net.n, "step": h, "n_steps": n_steps,
        "record_every": int(record_every), "t0": t0, "duration": float(duration),
        "schedule": schedule.description, "switching": switching.description,
        "disturbance": disturbance.description if disturbance is not None else "none",
        "integrator": "RK4, cubic Hermite history (DelayBuffer), sigma held per step",
        "params": list(plant.params),
        "delay": profile.as_dict(), "tau_bound": tau_bound,
        "tau_max": tau_max,
        "delay_rate_bounded": bool(profile.rate_bounded),
        "rho_offsets": ("none" if off_kind is None else
                        offsets.description if off_kind == "held" else "user function delta(t)"),
        "controller_rho": controller_rho if off_kind is not None else "common (no offsets)",
        "mismatch_max": [float(v) for v in stages.mis_max],
        # each agent's plant rho over the recorded samples: [min, max] per parameter (with
        # offsets rho_i may leave the box; MATH 9.3 only needs rho_bar inside it)
        "rho_agent_range": [[float(rho_rec[..., j].min()), float(rho_rec[..., j].max())]
                            for j in range(plant.box.s)],
    }


def simulate(net: Network, schedule: Schedule, switching: Switching, duration: float, *,
             step: float | None = None, disturbance: Disturbance | None = None,
             x0=None, xk0=None, t0: float = 0.0, record_every: int = 1, blowup: float = 1e8,
             meta: dict[str, Any] | None = None, progress: bool = False,
             blas_threads: int | None = 1, delay: DelayProfile | None = None,
             rho_offsets=None, controller_rho: str = "own") -> SimResult:
    """Integrate the network from t0 to t0 + duration.

    net: compiled :class:`Network`; schedule: the common rho_bar(t); switching: sigma(t) (modes
    in 0..m-1); disturbance: w(t) (None: zero); x0, xk0: initial histories for t <= t0 (arrays
    broadcastable to (N, n) or functions t -> (N, n); defaults zero); step: h (default
    :func:`default_step`); record_every: keep every k-th step in the result arrays (norms use
    every step); blowup: |state| that counts as divergence (raises :class:`DivergenceError`).
    blas_threads: BLAS threads during the run (default 1: the per-agent matrices are at most a
    few dozen wide, and threads only contend on a shared machine; None leaves BLAS alone).

    delay: a :class:`lpvctrl.netsim.signals.DelayProfile` (default :class:`PlantDelay`, the
    plant's tau(rho_bar(t))). Every link uses x(t - tau(t)), read from the history buffer at
    that instant (on or off the step grid; for :class:`SampledExchange` it is the send instant
    of the sample in use). Jumps of a sample-and-hold profile are taken as left limits by the
    stage that ends a step and as right limits by the next step (as for sigma), so holds whose
    jumps fall on the step grid are integrated exactly (a SampledExchange arrival within 1e-9 h
    of a grid point is taken at it). Before running, tau is checked to lie in
    [0, bound] (the plant's tau_bar for the default, the profile's own bound otherwise); the
    meta records the profile, ``tau_bound`` and the observed ``tau_max`` (compare them with the
    certificate's delay coverage; ``delay_rate_bounded`` False means only an any-rate, Q = 0,
    certificate covers the run).

    rho_offsets: per-agent scheduling (MATH §9.3): agent i's plant runs on rho_bar(t) +
    delta_i(t). A :class:`RhoOffsets` (piecewise constant, held over each step at its value at
    the step start, like sigma), an array broadcastable to (N, s) (constant), or a function
    t -> (N, s) (evaluated at every stage time: give a smooth one). controller_rho: "own" (each
    controller on its agent's rho_i, the physical case) or "common" (controllers on rho_bar).
    The delay always uses rho_bar. Stages where every offset is zero use the compiled common-rho
    map (bit-for-bit the run without offsets); others the per-agent map
    (:meth:`Network.evaluate_agents`). Meta records ``mismatch_max`` (s,), the largest |delta|.

    The run ends at the first step point at or after t0 + duration (n_steps = ceil(duration / h)).
    Returns :class:`SimResult` with T = floor(n_steps / record_every) + 1 samples; ``rho`` is
    (T, N, s) (each agent's plant), ``rho_common`` (T, s), ``tau`` (T,).
    """
    limits = nullcontext()
    if blas_threads is not None:
        from threadpoolctl import threadpool_limits

        limits = threadpool_limits(limits=int(blas_threads), user_api="blas")
    with limits:
        profile = _check_run(duration, record_every, controller_rho, delay)
        plant = net.plant
        h = default_step(net) if step is None else float(step)
        check_step(net, h)
        switching.check_family(net.m)
        N, n, s_par = net.N, net.n, plant.box.s
        off_kind, offsets = _offsets_plan(rho_offsets, N, s_par)
        n_steps = int(math.ceil(duration / h - 1e-9))  # ends at the first step point >= t0 + duration
        t_grid = t0 + h * np.arange(n_steps + 1)
        # validate the schedule on stage times (step points and midpoints) before running
        stage_t = t0 + 0.5 * h * np.arange(2 * n_steps + 1)
        schedule.check(plant.box, stage_t)
        sig_grid = np.asarray(switching.sigma(t_grid), dtype=np.int64).reshape(-1)
        wfun = None
        if disturbance is not None and (disturbance.terms or disturbance.full):
            wfun = disturbance.bind(N, net.nw)
        rho_all, _ = schedule.sample(stage_t)
        tau_all, tau_left, tau_bound, tau_max = _delay_samples(profile, plant, schedule, rho_all, stage_t, t_grid, h, t0)
        mono_all = net.monomials(rho_all)

        buf = DelayBuffer(N, 2 * n, history=max(plant.delay.tau_bar, tau_bound) + 3 * h, dt=h)
        hist = _history_fn(N, n, x0, xk0)
        buf.set_history(hist)
        stages = _Stages(net, buf, h, stage_t, t_grid, rho_all, mono_all, wfun, off_kind, offsets, controller_rho)
        rec = _Recorder(net, n_steps, record_every, rho_all)
        _rk4(stages, rec, hist(t0).copy(), sig_grid, t_grid, tau_all, tau_left, h, blowup, progress)
        md = _run_meta(net, h, n_steps, record_every, t0, duration, schedule, switching, disturbance, profile,
                       tau_bound, tau_max, stages, controller_rho, rec.rho_rec)
        md.update(meta or {})
        z_l2, w_l2 = rec.l2(h)
        idx = rec.rec_idx
        return SimResult(
            t=t_grid[idx], sigma=sig_grid[idx], rho=rec.rho_rec, tau=tau_all[2 * idx],
            z_l2=z_l2, w_l2=w_l2, meta=md, rho_common=rho_all[2 * idx], **rec.out)
