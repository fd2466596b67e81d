"""Falsification: search the admissible signals for the largest ||z||_2 / ||w||_2 (a lower bound
on the true L2 gain), beside the certificate (the upper bound) and the frozen H-inf peak.

Search space (what the certificate of MATH §3.4 quantifies over), decoded from a real vector
theta so that every point is admissible by construction:

* rho(t) = c + A sin(Omega t + phi) per parameter, with c +- A inside the box and A Omega within
  the rate bound; tau = tau(rho(t)) (the plant's delay model, as the certificate assumes);
* sigma(t): topology k1 on [0, f T), then k2 (both from the plant's family);
* w(t) = e(t) Re[(v d^T) exp(i (omega t + beta t^2 / 2))]: a chirp/sine carrier (omega >= 0,
  beta = chirp rate) on agent weights v (N,) and complex channel direction d (nw,), under an
  envelope e(t) = sum_k a_k cos(k pi t / T) (k < K: a multisine in the envelope; a pulse-like
  envelope is reachable too), scaled to unit energy on the step grid.

The objective is the network simulator's ratio from zero initial state over [0, T]. CMA-ES
(:mod:`cma`) proposes generations; each generation's simulations are Dask tasks. The search may
start at the frozen worst case (the default, ``seed_frozen``): rho* constant, the topology and
eigenvector of the worst network eigenvalue lambda*, the peak frequency omega* and the top right
singular vector of the frozen transfer matrix there. That is legitimate: any lower bound found
by simulation is a lower bound, however the search was started.

The frozen H-inf peak is taken over rho on a grid (9 points per axis) x the eigenvalues the
network's patterns realise (the network is a direct sum of those modal loops when rho and sigma
are frozen, so this peak is the largest gain a frozen network can show) with lpvctrl.certify.dde
.hinf_sweep, refined in frequency; the peak over the whole design range [lam_min, lam_max] is
reported too. A finite horizon T from zero state can only approach the frozen peak from below.

Steps: the search simulates with twice the network's default step where the integrator accepts
it (:func:`search_step`: it only ranks candidates); the best point is then simulated at the
default step h (gamma_found, and the replay) and at h / 2: the difference is the integration
error estimate. gamma_found > gamma_certified + error is a counterexample to the certificate.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SignalSpace", "frozen_peak", "evaluate", "falsify", "search_step", "K_ENVELOPE"]

K_ENVELOPE = 4


#: the most simulations and the longest horizon (s) a search may ask for, checked before it starts
MAX_BUDGET = 10**6
MAX_DURATION = 3600.0


def _sig(x):
    return 1.0 / (1.0 + np.exp(-np.asarray(x, float)))


def _logit(p):
    p = min(max(float(p), 1e-6), 1 - 1e-6)
    return math.log(p / (1 - p))


@dataclass(frozen=True)
class SignalSpace:
    """Layout of theta and the decoding into admissible signals (picklable; workers rebuild the loop)."""

    plant: str
    controller: str
    N: int
    nw: int
    m: int
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    rate: tuple[float, ...]
    T: float
    omega_scale: float

    @property
    def s(self) -> int:
        return len(self.lower)

    @property
    def sizes(self) -> dict[str, int]:
        s = self.s
        return {"rho_c": s, "rho_a": s, "rho_w": s, "rho_phi": s, "k1": 1, "k2": 1, "f": 1, "v": self.N,
                "d_re": self.nw, "d_im": self.nw, "omega": 1, "beta": 1, "env": K_ENVELOPE - 1}

    @property
    def dim(self) -> int:
        return sum(self.sizes.values())

    def split(self, theta) -> dict[str, np.ndarray]:
        theta = np.asarray(theta, float)
        out, o = {}, 0
        for k, n in self.sizes.items():
            out[k] = theta[o:o + n]
            o += n
        return out

    def join(self, parts: dict[str, Any]) -> np.ndarray:
        return np.concatenate([np.asarray(parts[k], float).reshape(n) for k, n in self.sizes.items()])

    def decode(self, theta) -> dict[str, Any]:
        """theta -> the signals' parameters (all admissible by construction)."""
        p = self.split(theta)
        lo, hi, rate = np.array(self.lower), np.array(self.upper), np.array(self.rate)
        c = lo + (hi - lo) * _sig(p["rho_c"])
        A = np.minimum(c - lo, hi - c) * _sig(p["rho_a"] - 3.0)
        Om = np.where(A > 1e-12, rate / np.maximum(A, 1e-12), 0.0) * _sig(p["rho_w"])
        m = self.m
        k1 = int(min(m - 1, math.floor(m * float(_sig(p["k1"][0])))))
        k2 = int(min(m - 1, math.floor(m * float(_sig(p["k2"][0])))))
        f = float(_sig(p["f"][0]))
        return {"rho_center": c.tolist(), "rho_amplitude": A.tolist(), "rho_frequency": Om.tolist(),
                "rho_phase": p["rho_phi"].tolist(), "topology_first": k1, "topology_then": k2,
                "switch_time": f * self.T, "agent_weights": p["v"].tolist(), "direction_re": p["d_re"].tolist(),
                "direction_im": p["d_im"].tolist(), "omega": abs(float(p["omega"][0])) * self.omega_scale,
                "chirp_rate": float(p["beta"][0]) * self.omega_scale / self.T,
                "envelope": [1.0] + p["env"].tolist(), "T": self.T}

    def seed_theta(self, rho, k: int, v, d, omega: float) -> np.ndarray:
        lo, hi = np.array(self.lower), np.array(self.upper)
        frac = np.where(hi > lo, (np.asarray(rho, float) - lo) / np.where(hi > lo, hi - lo, 1.0), 0.5)
        kk = _logit((k + 0.5) / self.m)
        return self.join({"rho_c": [_logit(x) for x in frac], "rho_a": -3.0 * np.ones(self.s),
                          "rho_w": np.zeros(self.s), "rho_phi": np.zeros(self.s), "k1": [kk], "k2": [kk], "f": [0.0],
                          "v": v, "d_re": np.real(d), "d_im": -np.imag(d), "omega": [omega / self.omega_scale],
                          "beta": [0.0], "env": np.zeros(K_ENVELOPE - 1)})


# ============================================================================ frozen peak
def frozen_peak(plant, ctrl, lams=None, n_rho: int = 9) -> dict[str, Any]:
    """Peak of the frozen modal loops' H-inf norm over rho (grid) x lams (default: the
    eigenvalues of the plant's patterns), refined in frequency around the grid's best."""
    from lpvctrl.certify.dde import hinf_sweep, hinf_sweep_many, spectral_abscissa
    from lpvctrl.model.modal import closed_loop

    if lams is None:
        lams = np.unique(np.round(np.asarray(plant.patterns.eigenvalues, float).ravel(), 10))
    box = plant.box
    axes = [np.linspace(lo, hi, n_rho) for lo, hi in zip(box.lower, box.upper)]
    loops, at = [], []
    for rho in itertools.product(*axes):
        rho = np.array(rho)
        g = ctrl.at(rho)
        tau = float(plant.delay.tau(rho))
        for lam in lams:
            loops.append(closed_loop(plant, g, rho, float(lam)))
            at.append((rho.tolist(), float(lam), tau))
    hs, ws = hinf_sweep_many(loops, [a[2] for a in at])  # the refinements of every loop batched together
    best = {"peak": -1.0}
    for cl, h, w, (rho, lam, tau) in zip(loops, hs, ws, at):
        if h > best["peak"]:
            best = {"peak": float(h), "omega": float(w), "rho": rho, "lam": lam, "tau": tau, "cl": cl}
    cl, tau, w = best["cl"], best["tau"], best["omega"]
    fine = np.unique(np.clip(np.concatenate([[0.0], w * np.linspace(0.8, 1.25, 401)]), 0, None))
    h2, w2 = hinf_sweep(cl, tau, fine)
    if h2 > best["peak"]:
        best.update(peak=h2, omega=w2)
    best["abscissa"] = spectral_abscissa(cl.A1, cl.A2, tau)
    e = np.exp(-1j * best["omega"] * tau)
    G = (cl.C1 + cl.C2 * e) @ np.linalg.solve(1j * best["omega"] * np.eye(cl.d) - cl.A1 - cl.A2 * e, cl.B) + cl.D
    _, S, Vh = np.linalg.svd(G)
    best["direction"] = np.conj(Vh[0])  # input direction: G d = S[0] u
    del best["cl"]
    return best


# ============================================================================ evaluation
def _net_for(plant_ref: str, ctrl_ref: str):
    from lpvctrl.campaign.tasks import _plant_and_controller
    from lpvctrl.netsim.network import Network, network_patterns

    plant, ctrl = _plant_and_controller(plant_ref, ctrl_ref)
    key = (plant_ref, ctrl_ref)
    net = _NETS.get(key)
    if net is None:
        pats, eig, _ = network_patterns(plant)
        net = _NETS[key] = Network(plant, ctrl, pats, eig)
    return plant, net


_NETS: dict = {}


def signals(space: SignalSpace, theta, step: float):
    """(schedule, switching, disturbance, energy) for theta; w scaled to unit energy on the step grid."""
    from lpvctrl.netsim.signals import disturbance_function, explicit_switching, schedule_from_functions

    q = space.decode(theta)
    plant, _ = _net_for(space.plant, space.controller)
    c, A, Om, ph = (np.array(q[k]) for k in ("rho_center", "rho_amplitude", "rho_frequency", "rho_phase"))
    fn = lambda t: c + A * np.sin(Om * np.asarray(t, float)[..., None] + ph)  # noqa: E731
    dfn = lambda t: A * Om * np.cos(Om * np.asarray(t, float)[..., None] + ph)  # noqa: E731
    sched = schedule_from_functions(fn, dfn, plant.params, "falsifier rho(t)")
    k1, k2, ts = q["topology_first"], q["topology_then"], q["switch_time"]
    if k1 == k2 or ts >= space.T:
        sw = explicit_switching([0.0], [k1], space.m)
    else:
        sw = explicit_switching([0.0, max(ts, 1e-9)], [k1, k2], space.m) if ts > 0 else \
            explicit_switching([0.0], [k2], space.m)
    D = np.outer(np.array(q["agent_weights"]), np.array(q["direction_re"]) + 1j * np.array(q["direction_im"]))
    om, beta, env, T = q["omega"], q["chirp_rate"], np.array(q["envelope"]), space.T
    kk = np.arange(env.size)

    def raw(t):
        """w(t) before scaling, (N, nw); t an array (..., ) gives (..., N, nw)."""
        t = np.asarray(t, float)
        e = np.cos(np.multiply.outer(t, kk) * (math.pi / T)) @ env
        return (e[..., None, None] * np.real(D * np.exp(1j * (om * t + 0.5 * beta * t * t))[..., None, None]))

    n = int(math.ceil(T / step - 1e-9))
    # w on the half-step grid, once: the fixed-step integrator asks for it at t_k, t_k + h/2 and
    # t_k + h (RK4 stages); other times are computed as asked
    half = raw(0.5 * step * np.arange(2 * n + 3))
    sq = np.sum(half[::2][:n + 1] ** 2, axis=(1, 2))
    energy = float(step * (sq.sum() - 0.5 * (sq[0] + sq[-1])))
    scale = 1.0 / math.sqrt(energy) if energy > 0 else 0.0
    half *= scale

    def w(t):
        j = round(2.0 * float(t) / step)
        if 0 <= j < half.shape[0] and abs(j * 0.5 * step - float(t)) <= 1e-9 * max(1.0, abs(float(t))):
            return half[j].copy()
        return scale * raw(float(t))

    dist = disturbance_function(w, full=True)
    return sched, sw, dist, energy


def search_step(net, h: float) -> float:
    """The step the search simulates with: 2 h where that is still inside what the integrator
    accepts for this network (:func:`lpvctrl.netsim.integrator.check_step`: RK4's stability region
    for the fastest frozen mode, at least 4 samples across the longest delay), else h. The search
    only ranks candidates; the best one is simulated again at h (the reported lower bound) and at
    h / 2 (its integration error)."""
    from lpvctrl.netsim.integrator import check_step

    try:
        check_step(net, 2.0 * h)
    except ValueError:
        return h
    return 2.0 * h


def evaluate(space: SignalSpace, theta, step: float | None = None, save: str | None = None) -> float:
    """||z||_2 / ||w||_2 of the network from zero initial state under the signals of theta
    (nan if w vanishes; inf if the run diverges)."""
    from lpvctrl.netsim.network import DivergenceError, default_step, simulate

    _, net = _net_for(space.plant, space.controller)
    h = default_step(net) if step is None else float(step)
    sched, sw, dist, energy = signals(space, theta, h)
    if energy <= 0:
        return math.nan
    try:
        n_steps = int(math.ceil(space.T / h - 1e-9))
        keep = max(1, n_steps // 2000) if save else 10 ** 9  # norms use every step whatever is kept
        res = simulate(net, sched, sw, space.T, step=h, disturbance=dist, record_every=keep,
                       meta={"falsifier": space.decode(theta)})
    except DivergenceError:
        return math.inf
    if save is not None:
        res.save(save)
    return res.gain


def _cma_search(client, space, h, x0, sigma0, seed, budget, patience, rtol, bar):
    """CMA-ES from x0, each generation's simulations a batch of Dask tasks at step h, until the
    budget (two simulations are left: the best point at the default step and at half of it), CMA-ES's own termination, a diverging run or
    ``patience`` generations without a gain over ``rtol``. Returns (best ratio, its theta, history,
    simulations used, why it stopped, the strategy)."""
    import cma

    from lpvctrl.campaign.runner import gather_interruptible

    used, best_f, best_x, history = 0, -math.inf, x0.copy(), []

    def run_batch(X):
        nonlocal used
        futs = client.map(evaluate, [space] * len(X), [np.asarray(x) for x in X], [h] * len(X), pure=False)
        vals = gather_interruptible(futs)  # not client.gather: Ctrl-C while waiting stops cleanly
        used += len(X)
        if bar is not None:
            bar.update(len(X))
        return [float(v) for v in vals]

    f0 = run_batch([x0])[0]
    if math.isfinite(f0):
        best_f, best_x = f0, x0.copy()
    history.append({"sims": used, "best": best_f})
    es = cma.CMAEvolutionStrategy(x0, sigma0, {"seed": int(seed) + 1, "verbose": -9, "maxfevals": budget,
                                               "popsize": max(8, 2 * (len(client.nthreads()) or 1) * 4)})
    stopped, flat = "budget", 0
    while used + es.popsize <= budget - 2:  # two left for the best point at h and h / 2
        cma_stop = {k: v for k, v in es.stop().items() if k != "maxfevals"}
        if es.stop().get("maxfevals"):
            break
        if cma_stop:
            stopped = "CMA-ES terminated: " + ", ".join(sorted(cma_stop))
            break
        before = best_f
        X = es.ask()
        F = run_batch(X)
        for x, fv in zip(X, F):
            if math.isfinite(fv) and fv > best_f:
                best_f, best_x = fv, np.asarray(x).copy()
            if math.isinf(fv) and fv > 0:  # divergence: an unstable loop is an infinite gain
                best_f, best_x = fv, np.asarray(x).copy()
        es.tell(X, [-fv if math.isfinite(fv) else (-1e12 if fv > 0 else 0.0) for fv in F])
        history.append({"sims": used, "best": best_f})
        if math.isinf(best_f):
            stopped = "a run diverged (an infinite gain)"
            break
        gained = best_f > before * (1 + rtol) if math.isfinite(before) and before > 0 else best_f > before
        flat = 0 if gained else flat + 1
        if patience and flat >= patience:
            stopped = f"no gain over {rtol:.1%} in {patience} generations"
            break
    return best_f, best_x, history, used, stopped, es


# ============================================================================ search
def falsify(plant_ref: str, controller_ref: str = "published", *, budget: int = 500, out: str | Path,
            workers: int | None = None, scheduler: str | None = None, seed: int = 0, duration: float | None = None,
            progress: bool = True, seed_frozen: bool = True, gamma_source: str = "certify",
            client=None, patience: int = 3, rtol: float = 1e-3) -> dict[str, Any]:
    """Run the search; write ``out`` (JSON) and the worst run beside it (``<out stem>.worst.npz``).
    Returns the result dict (with "summary" text and "counterexample").

    The search stops at the budget, at CMA-ES's own termination criteria, or once ``patience``
    generations in a row have raised the best ratio by less than ``rtol`` (relative); patience 0
    spends the whole budget. The result's "stopped" says which."""
    import cma

    from lpvctrl.atomic import write_json_atomic
    from lpvctrl.campaign.runner import certified_gamma, dask_client, gather_interruptible
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim.network import controller_for, default_step

    out = Path(out)
    if out.suffix != ".json":
        raise ValueError(f"--out: expected a .json file name, given {str(out)!r}")
    if not out.parent.is_dir():
        raise ValueError(f"--out: the folder {str(out.parent)!r} does not exist")
    if isinstance(budget, bool) or not isinstance(budget, int) or not 4 <= budget <= MAX_BUDGET:
        raise ValueError(f"--budget: expected an integer in [4, {MAX_BUDGET}] (simulations), given {budget!r}")
    if isinstance(patience, bool) or not isinstance(patience, int) or patience < 0:
        raise ValueError(f"--patience: expected an integer >= 0 (generations; 0 = the whole budget), given {patience!r}")
    if not (math.isfinite(rtol) and rtol >= 0):
        raise ValueError(f"rtol: expected a finite number >= 0, given {rtol!r}")
    if duration is not None and not (math.isfinite(duration) and 0 < duration <= MAX_DURATION):
        raise ValueError(f"--duration: expected a positive number of seconds, at most {MAX_DURATION:g}, "
                         f"given {duration!r}")  # each simulation records its whole horizon
    plant = load_plant(plant_ref)
    ctrl = controller_for(controller_ref, plant)
    t_start = time.perf_counter()
    fz = frozen_peak(plant, ctrl)
    fz_all = frozen_peak(plant, ctrl, lams=np.linspace(*plant.lam_range, 9))
    gamma, cover = certified_gamma(gamma_source, plant, ctrl)
    if duration is None:
        duration = float(np.clip(25.0 / max(1e-6, -fz["abscissa"]), 20.0, 600.0))
    _, net = _net_for(plant_ref, controller_ref)
    h = default_step(net)
    h_search = search_step(net, h)
    space = SignalSpace(plant_ref, controller_ref, net.N, net.nw, net.m, tuple(map(float, plant.box.lower)),
                        tuple(map(float, plant.box.upper)), tuple(map(float, plant.box.rate)), float(duration),
                        omega_scale=max(1.0, 2.0 * fz["omega"]))
    rng = np.random.default_rng(seed)
    if seed_frozen:
        lam = fz["lam"]
        k, v = None, None
        for kk, P in enumerate(net.patterns):
            ev, V = np.linalg.eigh(P.toarray())
            j = int(np.argmin(np.abs(ev - lam)))
            if abs(ev[j] - lam) < 1e-8:
                k, v = kk, V[:, j]
                break
        x0 = space.seed_theta(fz["rho"], k, v, fz["direction"], fz["omega"])
        sigma0 = 0.15
        seed_desc = (f"frozen worst case: rho = {fz['rho']}, lambda = {lam:.6g} (topology {k}, its eigenvector), "
                     f"omega = {fz['omega']:.4g} rad/s, top right singular vector of G(j omega)")
    else:
        x0 = rng.normal(size=space.dim)
        sigma0 = 1.0
        seed_desc = "random start (no frozen worst-case seeding)"
    own = client is None
    cluster = None
    if own:
        client, cluster = dask_client(workers, scheduler)
    bar = None
    if progress:
        from lpvctrl.console import progress_bar

        bar = progress_bar(progress, budget, f"falsify {plant.name}", "sim")
    try:
        search = _cma_search(client, space, h_search, x0, sigma0, seed, budget, patience, rtol, bar)
        f_search, best_x, history, used, stopped, es = search
        # the best point at the simulation step h (the reported value, and its replay) and with the
        # step halved (the integration error); each counts as a simulation
        half = client.submit(evaluate, space, best_x, h / 2.0, pure=False)
        replay = out.with_suffix(".worst.npz")
        best_f = evaluate(space, best_x, h, save=str(replay))
        f_half = gather_interruptible([half])[0]
        used += 2
        if bar is not None:
            bar.update(2)
    finally:
        if bar is not None:
            bar.close()
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    err = abs(best_f - f_half) if math.isfinite(best_f) and math.isfinite(f_half) else math.nan
    counter = bool(math.isfinite(gamma) and best_f > gamma + (err if math.isfinite(err) else 0.0))
    res = {
        "plant": plant.name, "plant_ref": plant_ref, "controller": controller_ref, "budget": budget,
        "simulations": used, "stopped": stopped, "patience": patience, "duration": duration, "step": h,
        "search_step": h_search, "gamma_found_search_step": f_search, "seed": seed,
        "search_start": seed_desc,
        "gamma_found": best_f, "gamma_found_half_step": f_half, "integration_error": err,
        "gamma_certified": gamma, "gamma_covers": cover,
        "frozen_peak": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in fz.items()
                        if k != "direction"},
        "frozen_peak_design_range": fz_all["peak"],
        "found_over_frozen": best_f / fz["peak"] if fz["peak"] > 0 else math.nan,
        "found_over_certified": best_f / gamma if math.isfinite(gamma) and gamma > 0 else math.nan,
        "counterexample": counter, "worst_signals": space.decode(best_x), "theta": best_x.tolist(),
        "replay": str(replay), "history": history, "wall_s": time.perf_counter() - t_start,
        "optimiser": f"CMA-ES (cma {cma.__version__}), popsize {es.popsize}, sigma0 {sigma0}",
    }
    res["summary"] = (
        f"falsify {plant.name} ({controller_ref}): gamma_found = {best_f:.6g} (lower bound; integration error "
        f"{err:.2g} by step halving) after {used} simulations of {duration:.4g} s (stopped: {stopped})\n"
        f"  frozen H-inf peak {fz['peak']:.6g} (at rho {np.round(fz['rho'], 4).tolist()}, lambda {fz['lam']:.4g}, "
        f"omega {fz['omega']:.4g}); over the design range of lambda {fz_all['peak']:.6g}\n"
        f"  gamma_certified {gamma:.6g}; found / frozen peak = {res['found_over_frozen']:.4f}, "
        f"found / certified = {res['found_over_certified']:.4f}\n"
        f"  gamma covers: {cover}\n"
        "  searched: rho(t) in the plant box within its rate bounds, any switching in the family, w(t) from a zero "
        "initial state, the plant's delay tau(rho(t))\n"
        f"  worst signals replay: {replay}")
    write_json_atomic(res, out)
    return res
