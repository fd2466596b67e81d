"""The network DDE simulator against independent answers.

(a) network run = N decoupled modal runs mapped back through U (MATH §1.4), under switching;
(b) scalar DDEs with exact solutions, measured convergence order;
(c) ||z||_2 / ||w||_2 for the paper's pulse below the certified gamma (MATH §5.3);
(d) Olfati-Saber & Murray delay bound for x' = -L x(t - tau); locality of the controller.
"""

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from lpvctrl import signals
from lpvctrl.netsim import network as netsim
from lpvctrl.model.controller import Controller
from lpvctrl.model.patterns import PatternFamily
from lpvctrl.model.plant import Delay, ParameterBox, Plant
from lpvctrl.model.plantfile import load_plant
from lpvctrl.paper.published import published_controller


# ----------------------------------------------------------------------------- helpers
def scalar_plant(a=0.0, b_local=0.0, b_net=0.0, tau=1.0, P=((1.0,),), lam_range=(0.0, 2.0)):
    """x' = a x + b_local x(t-tau) + b_net (P x)(t-tau), n = 1, one dummy parameter."""
    c = lambda v: np.array([[[v]], [[0.0]]])
    parts = {"A_a1": c(a), "A_a2": c(b_local), "A_b2": c(b_net)}
    P = np.atleast_2d(np.asarray(P, float))
    return Plant(name="scalar", dims={"n": 1, "nw": 1, "nu": 1, "nz": 1, "ny": 1},
                 box=ParameterBox(("p",), [0.0], [1.0], [0.0]), delay=Delay(tau, [0.0], tau),
                 patterns=PatternFamily(P[None]), parts=parts, lam_range=lam_range)


def zero_controller():
    z = np.zeros((2, 1, 1))
    return Controller("scalar", ("p",), [0.0], [1.0], {k: z for k in ("Ma", "Mb", "Ba", "Ca", "Cb", "Da")})


def run_scalar(plant, h, T, x0):
    pats, eig, _ = netsim.network_patterns(plant)
    net = netsim.Network(plant, zero_controller(), pats, eig)
    res = netsim.simulate(net, signals.constant_schedule([0.5], ["p"]), signals.constant_switching(0, 1),
                          T, step=h, x0=x0)
    return res


# ----------------------------------------------------------------------------- (b)
def test_sine_history_is_exact_solution_and_order_at_least_3():
    tau = 1.5 * np.pi
    plant = scalar_plant(b_local=1.0, tau=tau)
    errs = []
    hs = np.array([0.1, 0.05, 0.025, 0.0125])
    for h in hs:
        res = run_scalar(plant, h, 8.0, lambda t: np.array([[np.sin(t)]]))
        errs.append(np.abs(res.x[:, 0, 0] - np.sin(res.t)).max())
    # tau / h has a different fractional part for each h, so the interpolation error constant
    # (Hermite: s^2 (1-s)^2 at offset s) varies from h to h: fit the order over all four steps
    order = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert errs[-1] < 1e-9
    assert order >= 3.0, (errs, order)


def method_of_steps(T):
    """Exact piecewise-polynomial solution of x' = -x(t-1), x = 1 on [-1, 0]: list of pieces on [k, k+1]."""
    pieces = [Polynomial([1.0])]  # history on [-1, 0]
    for k in range(int(np.ceil(T))):
        prev = pieces[-1]  # valid on [k-1, k]; shifted to [k, k+1]: x(t-1)
        shifted = prev(Polynomial([-1.0, 1.0]))
        anti = (-shifted).integ()
        start = prev(float(k))
        pieces.append(anti - anti(float(k)) + start)
    return pieces[1:]


def test_method_of_steps_and_order():
    T = 8.0
    pieces = method_of_steps(T)
    # sanity on the closed form itself: x = 1 - t on [0, 1], t^2/2 - 2t + 3/2 on [1, 2]
    assert abs(pieces[0](1.0)) < 1e-15 and abs(pieces[1](2.0) + 0.5) < 1e-14
    exact = lambda t: np.array([pieces[min(int(np.floor(s)), int(T) - 1)](s) for s in t])
    plant = scalar_plant(b_local=-1.0, tau=1.0)
    errs = []
    for h in (0.2, 0.1, 0.05):
        res = run_scalar(plant, h, T, 1.0)
        e = np.abs(res.x[:, 0, 0] - exact(res.t))
        # on [0, 4] the pieces have degree <= 4: the integrand x(t-1) is a cubic, which RK4
        # (Simpson) integrates and cubic Hermite interpolates exactly -> only rounding
        assert e[res.t <= 4.0 + 1e-9].max() < 1e-12
        errs.append(e.max())
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders >= 3.0), (errs, orders)
    assert errs[-1] < 1e-7


# ----------------------------------------------------------------------------- (a)
def modal_reference(plant, ctrl, eig, U, sched, sig_grid, h, n_steps, X0, wfun):
    """Independent integration of the N modal loops (MATH §1.3, §2): RK4 with cubic-Hermite
    history stored in plain arrays; same stage/hold conventions as the network integrator."""
    N, n = X0.shape
    Th, Zh, Dh = [], [], []
    Xi0 = np.concatenate([U.T @ X0, np.zeros((N, n))], axis=1)  # modal history, constant

    def hist(t):
        if t < 0 or not Th:
            return Xi0
        T = np.array(Th)
        k = min(max(int(np.searchsorted(T, t, side="right")) - 1, 0), len(T) - 2) if len(T) > 1 else 0
        if len(T) == 1:
            return Zh[0] + (t - T[0]) * Dh[0]
        a, b = T[k], T[k + 1]
        hh = b - a
        s = (t - a) / hh
        return ((1 + 2 * s) * (1 - s) ** 2 * Zh[k] + s * s * (3 - 2 * s) * Zh[k + 1]
                + hh * (s * (1 - s) ** 2 * Dh[k] + s * s * (s - 1) * Dh[k + 1]))

    def rhs(t, Xi, sig):
        rho = sched.rho(t)
        tau = float(plant.delay.tau(rho))
        Xd = hist(t - tau)
        g = ctrl.at(rho)
        W = wfun(t)
        What = U.T @ W
        out = np.zeros_like(Xi)
        for i in range(N):
            lam = eig[sig, i]
            M = plant.modal(rho, lam)
            x, xk, xd, xkd = Xi[i, :n], Xi[i, n:], Xd[i, :n], Xd[i, n:]
            y = M["C21"] @ x + M["C22"] @ xd + M["D21"] @ What[i]
            u = g["Ca"] @ xk + lam * g["Cb"] @ xkd + g["Da"] @ y
            out[i, :n] = M["A1"] @ x + M["A2"] @ xd + M["B1"] @ What[i] + M["B2"] @ u
            out[i, n:] = g["Ma"] @ xk + lam * g["Mb"] @ xkd + g["Ba"] @ y
        return out

    Xi = Xi0.copy()
    F = rhs(0.0, Xi, sig_grid[0])
    Th.append(0.0); Zh.append(Xi.copy()); Dh.append(F)
    traj = [Xi.copy()]
    for k in range(n_steps):
        t, sig = k * h, sig_grid[k]
        k1 = F
        k2 = rhs(t + h / 2, Xi + h / 2 * k1, sig)
        k3 = rhs(t + h / 2, Xi + h / 2 * k2, sig)
        k4 = rhs(t + h, Xi + h * k3, sig)
        Xi = Xi + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = rhs(t + h, Xi, sig)
        Th.append((k + 1) * h); Zh.append(Xi.copy()); Dh.append(F)
        if sig_grid[k + 1] != sig:
            F = rhs(t + h, Xi, sig_grid[k + 1])
        traj.append(Xi.copy())
    return np.array(traj)  # (T, N, 2n)


@pytest.mark.parametrize("name, T, period", [("unicycle", 2.0, 0.1), ("vtol", 8.0, 1.0)])
def test_network_equals_modal_runs_under_switching(name, T, period):
    plant, ctrl = load_plant(name), published_controller(name)
    fam = plant.patterns
    net = netsim.Network(plant, ctrl, [P for P in fam.matrices], fam.eigenvalues)
    h = netsim.default_step(net)
    sw = signals.paper_switching(fam.m, period, T, rng=11)
    rng = np.random.default_rng(5)
    X0 = rng.uniform(-1, 1, size=(fam.N, plant.n))
    dist = (signals.step(0.3, 0.5, channels=[0], agents=[0])
            + signals.disturbance_function(lambda t: np.sin(3 * t), channels=[1], agents=[2]))
    res = netsim.simulate(net, signals.plant_schedule(plant), sw, T, step=h, disturbance=dist, x0=X0)
    n_steps = int(round(T / h))
    sig_grid = sw.sigma(h * np.arange(n_steps + 1))
    assert len(set(sig_grid.tolist())) > 1  # the run really switches
    ref = modal_reference(plant, ctrl, fam.eigenvalues, fam.U, signals.plant_schedule(plant), sig_grid,
                          h, n_steps, X0, dist.bind(fam.N, plant.nw))
    back_x = np.einsum("ij,tjk->tik", fam.U, ref[:, :, :plant.n])
    back_k = np.einsum("ij,tjk->tik", fam.U, ref[:, :, plant.n:])
    scale = np.abs(res.x).max()
    # the two runs are the same linear scheme in coordinates related by the orthogonal U, so
    # they agree to rounding (~1e-14 relative); 1e-9 leaves room for accumulation.
    assert np.abs(res.x - back_x).max() <= 1e-9 * scale
    assert np.abs(res.xk - back_k).max() <= 1e-9 * max(scale, np.abs(res.xk).max())


# ----------------------------------------------------------------------------- (c)
@pytest.mark.parametrize("name, T, gamma", [("vtol", 200.0, 10.50), ("unicycle", 20.0, 0.731)])
@pytest.mark.parametrize("agents", [None, [0]])
def test_l2_gain_of_paper_pulse_below_certified_gamma(name, T, gamma, agents):
    # gamma: the analysis LMI (32) on the published gains, MATH §5.3 (0.731 and 10.50).
    # agents=None: the pulse on every agent (only the lambda = 0 mode); [0]: on agent 0 only,
    # which excites every mode, under switching.
    plant, ctrl = load_plant(name), published_controller(name)
    res = netsim.run(plant, ctrl, duration=T, seed=0, initial="zero",
                     disturbance=signals.pulse(0.5, 0.0, 5.0, agents=agents), record_every=100)
    assert 0 < res.gain < gamma
    if name == "vtol" and agents is None:
        # the uniform pulse excites only the lambda = 0 mode (the uniform vector is in the kernel
        # of every P), so the ratio does not depend on switching; MATH §5.5's independent
        # explicit-Euler run gives 0.154 (3 digits): allow the last digit plus O(h) quadrature.
        assert abs(res.gain - 0.154) < 0.003


# ----------------------------------------------------------------------------- (d)
def ring_laplacian(N):
    L = 2 * np.eye(N) - np.roll(np.eye(N), 1, axis=1) - np.roll(np.eye(N), -1, axis=1)
    return L


@pytest.mark.parametrize("factor", [0.95, 1.05])
def test_consensus_delay_bound(factor):
    # x' = -L x(t - tau): disagreement decays iff tau < tau* = pi / (2 lam_max)
    # (Olfati-Saber & Murray 2004). The rightmost root of the lam_max mode s + lam e^{-s tau} = 0
    # is s = W0(-lam tau) / tau (Lambert W), an independent prediction of the rate.
    from scipy.special import lambertw

    N = 6
    L = ring_laplacian(N)
    lam_max = np.linalg.eigvalsh(L).max()  # = 4 for an even ring
    tau = factor * np.pi / (2 * lam_max)
    rate = float((lambertw(-lam_max * tau, 0) / tau).real)
    assert (rate < 0) == (factor < 1)
    plant = scalar_plant(b_net=-1.0, tau=tau, P=L, lam_range=(0.0, 4.0))
    x0 = np.cos(np.pi * np.arange(N))[:, None]  # the alternating (lam_max) mode, mean 0
    x0 = x0 + 0.3 * np.sin(2 * np.pi * np.arange(N) / N)[:, None]
    T = 80.0
    res = run_scalar(plant, tau / 8, T, x0)
    dis = np.linalg.norm(res.x[:, :, 0] - res.x[:, :, 0].mean(axis=1, keepdims=True), axis=1)
    peak = lambda a, b: dis[(res.t >= a) & (res.t <= b)].max()  # 5 s > 3 oscillation periods
    measured = np.log(peak(T - 5, T) / peak(T / 2 - 5, T / 2)) / (T / 2)
    if factor < 1:
        assert dis[-1] < 1e-2 * dis[0]
    else:
        assert dis[-1] > 1e2 * dis[0]
    # |Re s| ~ 0.1 1/s here; the peak estimate is within a few per cent of it
    assert abs(measured - rate) < 0.1 * abs(rate), (measured, rate)


def test_locality_non_neighbour_leaves_input_unchanged():
    plant, ctrl = load_plant("vtol"), published_controller("vtol")
    pats, eig, _ = netsim.network_patterns(plant, 12)  # rings sigma = 1, 2, 3
    net = netsim.Network(plant, ctrl, pats, eig)
    rng = np.random.default_rng(0)
    N, n = 12, plant.n
    Z, Zd, W = rng.normal(size=(N, 2 * n)), rng.normal(size=(N, 2 * n)), rng.normal(size=(N, plant.nw))
    rho = np.array([0.4])
    for sigma in range(net.m):
        base = net.evaluate(rho, sigma, Z, Zd, W)
        nb = net.neighbours(0, sigma)
        assert set(nb.tolist()) == {0, *[j % N for l in range(1, sigma + 2) for j in (l, -l)]}
        far = [j for j in range(N) if j not in nb]
        Z2, Zd2, W2 = Z.copy(), Zd.copy(), W.copy()
        Z2[far] += 5.0; Zd2[far] -= 3.0; W2[far] += 1.0
        alt = net.evaluate(rho, sigma, Z2, Zd2, W2)
        u, dk = net.rows["u"], slice(n, 2 * n)
        assert np.array_equal(alt[0, u], base[0, u]) and np.array_equal(alt[0, dk], base[0, dk])
        # ... while a neighbour's delayed controller state does change it (the test can fail)
        Zd3 = Zd.copy(); Zd3[nb[-1], n:] += 1.0
        assert not np.allclose(net.evaluate(rho, sigma, Z, Zd3, W)[0, u], base[0, u])


# ----------------------------------------------------------------------------- files, errors
def test_same_seed_same_file_and_atomic_save(tmp_path):
    plant, ctrl = load_plant("unicycle"), published_controller("unicycle")
    paths = []
    for k in range(2):
        res = netsim.run(plant, ctrl, duration=1.0, seed=42, disturbance=signals.pulse(0.5, 0, 5))
        paths.append(res.save(tmp_path / f"run{k}.npz"))
    other = netsim.run(plant, ctrl, duration=1.0, seed=43).save(tmp_path / "other.npz")
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert paths[0].read_bytes() != other.read_bytes()
    back = netsim.load_run(paths[0])
    T = back.t.size
    assert back.x.shape == (T, 5, 2) and back.u.shape == (T, 5, 2) and back.z.shape == (T, 5, 2)
    assert back.rho.shape == (T, 5, 2) and back.rho_common.shape == (T, 2)  # rho per agent (issue 9)
    assert back.sigma.shape == (T,) and back.tau.shape == (T,)
    assert np.allclose(back.tau, 0.09 * np.abs(np.cos(5 * back.t)))
    assert back.meta["seed"] == 42 and back.meta["N"] == 5
    assert not list(tmp_path.glob(".*tmp"))


def test_divergence_reports_time_and_agent_and_bad_input():
    plant = scalar_plant(a=5.0, tau=0.2, P=ring_laplacian(5) / 2)
    pats, eig, _ = netsim.network_patterns(plant)
    net = netsim.Network(plant, zero_controller(), pats, eig)
    x0 = np.zeros((5, 1)); x0[2] = 1.0
    with pytest.raises(netsim.DivergenceError) as info:
        netsim.simulate(net, signals.constant_schedule([0.5], ["p"]), signals.constant_switching(0, 1),
                        10.0, step=0.01, x0=x0, blowup=1e3)
    assert info.value.agent == 2 and abs(info.value.t - np.log(1e3) / 5) < 0.02
    uni, vt = load_plant("unicycle"), load_plant("vtol")
    with pytest.raises(ValueError, match="does not resolve the delay buffer"):
        netsim.run(uni, published_controller("unicycle"), duration=1.0, step=0.05)
    with pytest.raises(ValueError, match="controller: designed for plant 'vtol'"):
        netsim.run(uni, published_controller("vtol"), duration=1.0)
    with pytest.raises(ValueError, match="duration"):
        netsim.run(vt, published_controller("vtol"), duration=-1.0)
    with pytest.raises(ValueError, match="outside the family"):
        netsim.run(vt, published_controller("vtol"), duration=1.0,
                   switching=signals.explicit_switching([0.0], [3], m=4))
    with pytest.raises(ValueError, match="leaves the box"):
        netsim.run(vt, published_controller("vtol"), duration=1.0,
                   schedule=signals.constant_schedule([1.5], ["rho"]))


def test_cli_simulate_writes_run_and_recording_or_nothing(tmp_path):
    import argparse
    import shutil
    import subprocess

    from lpvctrl.app.cli_simulate import add_simulate_parser

    ap = argparse.ArgumentParser()
    add_simulate_parser(ap.add_subparsers())
    out, rrd = tmp_path / "run.npz", tmp_path / "run.rrd"
    a = ap.parse_args(["simulate", "vtol", "--out", str(out), "--duration", "2", "--disturbance", "pulse",
                       "--disturbance-channels", "0,4", "--rerun", str(rrd), "--quiet", "--seed", "3"])
    assert a.func(a) == 0
    run = netsim.load_run(out)
    assert run.x.shape == (41, 4, 4) and run.w.shape == (41, 4, 5)
    assert np.all(run.w[1, :, [1, 2, 3]] == 0) and np.all(run.w[1, :, [0, 4]] == 0.5)
    if shutil.which("rerun"):
        assert subprocess.run(["rerun", "rrd", "verify", str(rrd)], capture_output=True, timeout=60).returncode == 0
    assert rrd.stat().st_size > 0
    bad = tmp_path / "bad.npz"
    for argv in (["unicycle", "--controller", "published", "--agents", "2"],
                 ["unicycle", "--step", "0.05"], ["nowhere"], ["vtol", "--duration", "-3"]):
        a = ap.parse_args(["simulate", *argv, "--out", str(bad), "--quiet"])
        assert a.func(a) == 2
    assert not bad.exists()


@pytest.mark.slow
def test_l2_gain_of_our_synthesis_below_its_certificate():
    # our unicycle synthesis (MATH §5.4: gamma ~ 0.30); its certificate's gamma bounds the run
    from lpvctrl.synth import synthesize

    plant = load_plant("unicycle")
    res = synthesize(plant, mode="vertex")
    ctrl = res.controller
    run = netsim.run(plant, ctrl, duration=20.0, seed=0, initial="zero",
                     disturbance=signals.pulse(0.5, 0.0, 5.0), record_every=1000)
    assert 0 < run.gain < ctrl.gamma


def test_delay_shorter_than_step_reaching_zero_keeps_order():
    # tau(t) = 0.09 sin^2 t reaches 0 (like the unicycle's 0.09 |cos 5t|, but smooth, so that the
    # order is not limited by kinks of tau): the stages then read the extrapolated last Hermite
    # interval. Self-convergence against h = 1e-3 (its own error ~ (1e-3/5e-3)^4 = 1/625 of the
    # finest run's; against h = 5e-4, 2.5 times the work, the orders are the same to 3 digits).
    c = lambda v: np.array([[[v]], [[0.0]]])
    plant = Plant(name="s", dims={"n": 1, "nw": 1, "nu": 1, "nz": 1, "ny": 1},
                  box=ParameterBox(("p",), [0.0], [1.0], [2.0]), delay=Delay(0.0, [0.09], 0.09),
                  patterns=PatternFamily(np.ones((1, 1, 1))),
                  parts={"A_a1": c(-1.0), "A_a2": c(-3.0), "B_a1": c(1.0)})
    pats, eig, _ = netsim.network_patterns(plant)
    net = netsim.Network(plant, zero_controller(), pats, eig)
    sch = signals.schedule_from_functions(lambda t: np.array([np.sin(t) ** 2]),
                                          lambda t: np.array([np.sin(2 * t)]), ["p"])
    w = signals.disturbance_function(lambda t: np.sin(3 * t) ** 3)  # w(0) = w'(0) = 0: smooth start
    go = lambda h: netsim.simulate(net, sch, signals.constant_switching(0, 1), 4.0, step=h, disturbance=w)
    ref = go(0.001)
    errs = []
    for h in (0.02, 0.01, 0.005):
        r = go(h)
        assert (r.tau < h).mean() > 0.1  # the short-delay branch is really exercised
        errs.append(np.abs(r.x[:, 0, 0] - ref.x[:: int(round(h / 0.001)), 0, 0]).max())
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders >= 3.0), (errs, orders)
