"""The network simulator with delay profiles (MATH §9.1) and per-agent scheduling (MATH §9.3),
against independent answers: an exact event-by-event solution of a sampled-data scalar loop,
the constant-delay run, the common-rho run, and scipy's solve_ivp on the N-agent ODE built by
hand in Kronecker form."""

import dataclasses

import numpy as np
import pytest

from lpvctrl import signals
from lpvctrl.model.controller import Controller
from lpvctrl.model.patterns import PatternFamily
from lpvctrl.model.plant import Delay, ParameterBox, Plant
from lpvctrl.model.plantfile import load_plant
from lpvctrl.netsim import network as netsim
from lpvctrl.paper.published import published_controller


def scalar_net(c=-1.0, tau_bar=1.0):
    """x' = c x(t - tau(t)) (one agent, zero controller)."""
    cc = lambda v: np.array([[[v]], [[0.0]]])
    plant = Plant(name="scalar", dims={"n": 1, "nw": 1, "nu": 1, "nz": 1, "ny": 1},
                  box=ParameterBox(("p",), [0.0], [1.0], [0.0]), delay=Delay(tau_bar, [0.0], tau_bar),
                  patterns=PatternFamily(np.ones((1, 1, 1))), parts={"A_a2": cc(c)})
    z = np.zeros((2, 1, 1))
    ctrl = Controller("scalar", ("p",), [0.0], [1.0], {k: z for k in ("Ma", "Mb", "Ba", "Ca", "Cb", "Da")})
    pats, eig, _ = netsim.network_patterns(plant)
    return netsim.Network(plant, ctrl, pats, eig)


def event_solution(ex, c, T, t_query):
    """Exact solution of x' = c x(t_k(t)), x = 1 for t <= 0: between useful arrivals the right
    side is a constant, so x is piecewise linear; walk the arrivals in time order."""
    send, arr, ok = ex.rounds(T)
    order = np.argsort(arr[ok], kind="stable")
    s_d, a_d = send[ok][order], arr[ok][order]
    knots_t, knots_x = [0.0], [1.0]

    def x_at(s):
        if s <= 0:
            return 1.0
        if s == knots_t[-1]:
            return knots_x[-1]
        k = np.searchsorted(knots_t, s, side="right") - 1
        if k == len(knots_t) - 1:
            raise AssertionError("sample newer than the solution built so far")
        t0, t1 = knots_t[k], knots_t[k + 1]
        return knots_x[k] + (knots_x[k + 1] - knots_x[k]) * (s - t0) / (t1 - t0)

    held = -ex.period  # round -1
    slope = c * x_at(held)
    events = [(a, s) for a, s in zip(a_d, s_d) if a >= 0] + [(T, None)]
    for a, s in events:
        t_prev, x_prev = knots_t[-1], knots_x[-1]
        if a > t_prev:
            knots_t.append(a)
            knots_x.append(x_prev + slope * (a - t_prev))
        if s is not None and s > held:
            held = s
            slope = c * x_at(held)
    return np.interp(t_query, knots_t, knots_x)


@pytest.mark.parametrize("transport, loss, K", [(0.0, 0.0, 0), (0.1, 0.0, 0), (0.1, 0.5, 2)])
def test_sampled_exchange_run_is_exact_when_the_holds_fall_on_the_grid(transport, loss, K):
    # send period, transport delay and the step are commensurate: every jump of the age falls on
    # the step grid, the right side is constant over each step, and RK4 + Hermite reading of the
    # sample instants are exact (only rounding remains)
    net = scalar_net(c=-1.0, tau_bar=1.0)
    ex = signals.SampledExchange(0.25, transport=transport, packet_loss=loss, max_losses=K, seed=1)
    T = 6.0
    res = netsim.simulate(net, signals.constant_schedule([0.5], ["p"]), signals.constant_switching(0, 1), T,
                          step=0.05, x0=1.0, delay=ex)
    ref = event_solution(ex, -1.0, T, res.t)
    assert np.abs(res.x[:, 0, 0] - ref).max() < 1e-12
    if transport == 0.0 and loss == 0.0:  # x(k h_s) = (1 - h_s)^k by hand
        k = np.arange(0, 24)
        np.testing.assert_allclose(res.x[::5, 0, 0][k], 0.75 ** k, rtol=1e-12)
    np.testing.assert_allclose(res.tau, ex.age(res.t), atol=1e-15)
    assert res.meta["tau_bound"] == pytest.approx(ex.tau_bar_eff)
    # the supremum (open) is the left limit at an arrival on the grid: reached up to rounding
    assert res.meta["tau_max"] <= ex.tau_bar_eff + 1e-12 and not res.meta["delay_rate_bounded"]
    assert res.meta["delay"]["kind"] == "SampledExchange"


def test_jittered_exchange_converges_to_the_exact_solution():
    # with jitter the jumps fall between grid points: each costs a locally low-order step, so the
    # run converges (first order) to the exact event solution as h shrinks
    net = scalar_net(c=-1.0, tau_bar=1.0)
    ex = signals.SampledExchange(0.25, transport=0.02, packet_loss=0.4, max_losses=2, jitter=0.03, seed=5)
    errs = []
    for h in (0.02, 0.01, 0.005):
        res = netsim.simulate(net, signals.constant_schedule([0.5], ["p"]), signals.constant_switching(0, 1),
                              4.0, step=h, x0=1.0, delay=ex)
        errs.append(np.abs(res.x[:, 0, 0] - event_solution(ex, -1.0, 4.0, res.t)).max())
    assert errs[-1] < 5e-3 and errs[0] / errs[-1] > 3.0, errs


def test_constant_profile_reproduces_constant_delay_plant():
    vt = load_plant("vtol")
    const = dataclasses.replace(vt, delay=Delay(0.3, [0.0], 0.3))
    ctrl = published_controller("vtol")
    kw = dict(duration=10.0, seed=4, step=0.02, disturbance=signals.pulse(0.5, 0.0, 5.0, agents=[1]))
    ref = netsim.run(const, ctrl, **kw)
    for prof in (signals.ConstantDelay(0.3), signals.FunctionDelay(lambda t: 0.3 + 0 * t, 0.3)):
        got = netsim.run(vt, ctrl, delay=prof, **kw)
        assert np.abs(got.x - ref.x).max() <= 1e-12 * np.abs(ref.x).max()
        assert np.abs(got.z - ref.z).max() <= 1e-12 * np.abs(ref.z).max()
        np.testing.assert_array_equal(got.tau, 0.3)
    # a profile leaving its own declared bound is refused before running
    with pytest.raises(ValueError, match=r"delay: .* leaves \[0, 0.2\]"):
        netsim.run(vt, ctrl, duration=1.0, delay=signals.FunctionDelay(lambda t: 0.1 + 0.2 * np.sin(t) ** 2, 0.2))
    with pytest.raises(ValueError, match="delay: expected a delay profile"):
        netsim.run(vt, ctrl, duration=1.0, delay=0.3)


def test_zero_offsets_reproduce_the_common_rho_run_bit_for_bit():
    uni, ctrl = load_plant("unicycle"), published_controller("unicycle")
    kw = dict(duration=1.0, seed=8, disturbance=signals.pulse(0.5, 0, 5, agents=[0]))
    ref = netsim.run(uni, ctrl, **kw)
    for off in (np.zeros((5, 2)), lambda t: np.zeros((5, 2))):
        for mode in ("own", "common"):
            got = netsim.run(uni, ctrl, rho_offsets=off, controller_rho=mode, **kw)
            for k in ("x", "xk", "u", "y", "z", "rho", "rho_common", "tau"):
                assert np.array_equal(getattr(got, k), getattr(ref, k)), k
    assert ref.rho.shape == (ref.t.size, 5, 2)
    np.testing.assert_array_equal(ref.rho, np.repeat(ref.rho_common[:, None], 5, axis=1))


def test_per_agent_map_equals_compiled_map_at_a_common_rho():
    for name, N in (("unicycle", 5), ("vtol", 7)):
        plant, ctrl = load_plant(name), published_controller(name)
        pats, eig, _ = netsim.network_patterns(plant, N)
        net = netsim.Network(plant, ctrl, pats, eig)
        rng = np.random.default_rng(3)
        n = plant.n
        Z, Zd, W = rng.normal(size=(N, 2 * n)), rng.normal(size=(N, 2 * n)), rng.normal(size=(N, plant.nw))
        rho = plant.box.lower + (plant.box.upper - plant.box.lower) * rng.uniform(size=plant.box.s)
        R = np.tile(rho, (N, 1))
        for sig in range(net.m):
            a = net.evaluate(rho, sig, Z, Zd, W)
            b = net.evaluate_agents(R, R, sig, Z, Zd, W)
            assert np.abs(a - b).max() <= 1e-13 * np.abs(a).max()
            assert np.abs(net.evaluate_agents(R, rho, sig, Z, Zd, W) - a).max() <= 1e-13 * np.abs(a).max()
            c = net.evaluate_agents(R, R, sig, Z, Zd, W, full=False)
            assert np.abs(c - b[:, :2 * n]).max() <= 1e-13 * np.abs(a).max()


def kron_rhs(plant, ctrl, P, rho_p, rho_c, w):
    """The N-agent ODE at tau = 0, assembled block by block from the plant and controller
    matrices: returns (A (2nN, 2nN), B (2nN, N nw)) with state [x_1..x_N, xk_1..xk_N]."""
    N, n, ny, nu, nw = P.shape[0], plant.n, plant.ny, plant.nu, plant.nw
    # each coefficient stack c (s+1, p, q) at every agent's rho_i: c0 + sum_j rho_ij c_j
    at = lambda c, R: c[0][None] + np.einsum("is,spq->ipq", np.asarray(R, float), c[1:])
    parts = {k: at(c, rho_p) for k, c in plant.parts.items()}
    pa = lambda k, i: parts[k][i]
    gains = {k: at(c, rho_c) for k, c in ctrl.gains.items()}
    g = [{k: v[i] for k, v in gains.items()} for i in range(N)]
    Cy, Dy = np.zeros((N * ny, N * n)), np.zeros((N * ny, N * nw))
    Ax, Bw, Bu = np.zeros((N * n, N * n)), np.zeros((N * n, N * nw)), np.zeros((N * n, N * nu))
    Kk, Ky = np.zeros((N * n, N * n)), np.zeros((N * n, N * ny))
    Uk, Uy = np.zeros((N * nu, N * n)), np.zeros((N * nu, N * ny))
    blk = lambda i, a: slice(i * a, (i + 1) * a)
    for i in range(N):
        Cy[blk(i, ny), blk(i, n)] += pa("C_a21", i) + pa("C_a22", i)
        Dy[blk(i, ny), blk(i, nw)] += pa("D_a21", i)
        Ax[blk(i, n), blk(i, n)] += pa("A_a1", i) + pa("A_a2", i)
        Bw[blk(i, n), blk(i, nw)] += pa("B_a1", i)
        Bu[blk(i, n), blk(i, nu)] += pa("B_a2", i)
        Kk[blk(i, n), blk(i, n)] += g[i]["Ma"]
        Ky[blk(i, n), blk(i, ny)] += g[i]["Ba"]
        Uk[blk(i, nu), blk(i, n)] += g[i]["Ca"]
        Uy[blk(i, nu), blk(i, ny)] += g[i]["Da"]
        for k in range(N):
            if P[i, k] == 0:
                continue
            Cy[blk(i, ny), blk(k, n)] += P[i, k] * (pa("C_b21", i) + pa("C_b22", i))
            Dy[blk(i, ny), blk(k, nw)] += P[i, k] * pa("D_b21", i)
            Ax[blk(i, n), blk(k, n)] += P[i, k] * (pa("A_b1", i) + pa("A_b2", i))
            Bw[blk(i, n), blk(k, nw)] += P[i, k] * pa("B_b1", i)
            Bu[blk(i, n), blk(k, nu)] += P[i, k] * pa("B_b2", i)
            Kk[blk(i, n), blk(k, n)] += P[i, k] * g[i]["Mb"]
            Uk[blk(i, nu), blk(k, n)] += P[i, k] * g[i]["Cb"]
    # u = Uk xk + Uy (Cy x + Dy w)
    # u = Uk xk + Uy y, y = Cy x + Dy w
    A = np.block([[Ax + Bu @ Uy @ Cy, Bu @ Uk], [Ky @ Cy, Kk]])
    B = np.vstack([Bw + Bu @ Uy @ Dy, Ky @ Dy])
    return A, B


@pytest.mark.parametrize("mode, kind", [("own", "held"), ("common", "held"), ("own", "smooth")])
def test_offsets_without_delay_equal_solve_ivp_of_the_kronecker_ode(mode, kind):
    from scipy.integrate import solve_ivp

    plant, ctrl = load_plant("vtol"), published_controller("vtol")
    fam = plant.patterns
    N, n = fam.N, plant.n
    net = netsim.Network(plant, ctrl, list(fam.matrices), fam.eigenvalues)
    sch = signals.schedule_from_functions(lambda t: np.array([0.5 + 0.3 * np.sin(0.05 * t)]),
                                          lambda t: np.array([0.015 * np.cos(0.05 * t)]), ["rho"])
    T = 3.0
    if kind == "held":  # piecewise constant, jumps on the step grid, under switching
        off = signals.random_offsets(N, [0.2], 0.5, T, rng=9)
        sw = signals.explicit_switching([0.0, 1.0, 2.0], [0, 2, 1], fam.m)
        delta = lambda t: off(min(t, T))
        breaks = np.unique(np.concatenate([off.times, sw.times, [T]]))
    else:  # smooth per-agent offsets, fixed topology
        ph = np.arange(N)[:, None]
        off = lambda t: 0.2 * np.sin(1.3 * t + ph)
        delta = off
        sw = signals.constant_switching(1, fam.m)
        breaks = np.array([0.0, T])
    if kind == "held":
        wprof = lambda t: np.sin(2.0 * t)
        X0 = np.random.default_rng(2).uniform(-1, 1, size=(N, n))
    else:  # a smooth start (x = 0, w(0) = w'(0) = 0): the first step, which can only extrapolate
        # the single pushed point linearly, then costs nothing and the order is RK4's
        wprof = lambda t: np.sin(2.0 * t) ** 3
        X0 = np.zeros((N, n))
    dist = signals.disturbance_function(wprof, agents=[1])
    mask = np.zeros((N, plant.nw)); mask[1] = 1.0

    def rhs(t, z, a, sig):
        rb = sch.rho(t)
        rp = rb + (delta(a) if kind == "held" else delta(t))  # held: the piece starting at a
        rc = rp if mode == "own" else np.tile(rb, (N, 1))
        A, B = kron_rhs(plant, ctrl, np.asarray(fam.matrices[sig]), rp, rc, None)
        return A @ z + B @ (wprof(t) * mask).ravel()

    z = np.concatenate([X0.ravel(), np.zeros(N * n)])
    ref = []
    for a, b in zip(breaks[:-1], breaks[1:]):
        sol = solve_ivp(rhs, (a, b), z, args=(a, int(sw.sigma(a))), method="DOP853", rtol=1e-10, atol=1e-12,
                        dense_output=True)
        ref.append((a, b, sol.sol))
        z = sol.y[:, -1]
    ref_at = lambda t: next(s_(min(t, b)) for a, b, s_ in ref if a <= t <= b + 1e-12)

    errs = []
    for h in (0.02, 0.01):
        res = netsim.simulate(net, sch, sw, T, step=h, disturbance=dist, x0=X0, delay=signals.ConstantDelay(0.0),
                              rho_offsets=off, controller_rho=mode)
        R = np.array([ref_at(t) for t in res.t])
        e = max(np.abs(res.x.reshape(res.t.size, -1) - R[:, :N * n]).max(),
                np.abs(res.xk.reshape(res.t.size, -1) - R[:, N * n:]).max())
        errs.append(e / np.abs(R).max())
        np.testing.assert_allclose(res.rho, res.rho_common[:, None, :] + np.array([delta(t) for t in res.t]),
                                   rtol=0, atol=1e-15)
    if kind == "smooth":
        # RK4, tau = 0 read from the extrapolated last Hermite interval: fourth order
        assert errs[-1] < 5e-8 and errs[0] / errs[1] > 12.0, errs
    else:
        # a jump of rho_i (or sigma) kinks x at a grid point; with tau < h the next step's stages
        # read the previous interval's Hermite cubic continued across the kink (O(h) wrong
        # slope), a local O(h^2) error at each of the fixed number of jumps: second order
        assert errs[-1] < 1e-5 and errs[0] / errs[1] > 3.5, errs
    assert res.meta["mismatch_max"][0] == pytest.approx(
        np.abs(off.values).max() if kind == "held" else 0.2, rel=1e-3)
    assert res.meta["controller_rho"] == mode


def test_same_seed_same_run_with_exchange_and_mismatch(tmp_path):
    vt, ctrl = load_plant("vtol"), published_controller("vtol")
    mk = lambda seed, ex_seed: netsim.run(
        vt, ctrl, duration=5.0, seed=seed, rho_mismatch=[0.01], mismatch_period=0.5,
        delay=signals.SampledExchange(0.1, packet_loss=0.3, max_losses=2, jitter=0.01, seed=ex_seed))
    a, b = mk(3, 1).save(tmp_path / "a.npz"), mk(3, 1).save(tmp_path / "b.npz")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != mk(3, 2).save(tmp_path / "c.npz").read_bytes()  # another exchange seed
    assert a.read_bytes() != mk(4, 1).save(tmp_path / "d.npz").read_bytes()  # other offsets and initial state
    back = netsim.load_run(a)
    assert back.rho.shape == (back.t.size, 4, 1) and back.rho_common.shape == (back.t.size, 1)
    d = back.rho[:, :, 0] - back.rho_common[:, :1]
    assert np.abs(d).max() <= 0.01 and np.abs(d).max() > 0.005
    with pytest.raises(ValueError, match="rho_mismatch: expected 1 bounds"):
        netsim.run(vt, ctrl, duration=1.0, rho_mismatch=[0.1, 0.1])
    with pytest.raises(ValueError, match="controller_rho"):
        netsim.run(vt, ctrl, duration=1.0, rho_mismatch=[0.1], controller_rho="mine")
    with pytest.raises(ValueError, match=r"rho_offsets: expected offsets of shape \(K, 4, 1\)"):
        netsim.run(vt, ctrl, duration=1.0, rho_offsets=signals.random_offsets(5, [0.1], 1.0, 1.0, rng=0))


def test_cli_exchange_and_mismatch_flags(tmp_path):
    import argparse

    from lpvctrl.app.cli_simulate import add_simulate_parser

    ap = argparse.ArgumentParser()
    add_simulate_parser(ap.add_subparsers())
    out = tmp_path / "run.npz"
    a = ap.parse_args(["simulate", "vtol", "--out", str(out), "--duration", "3", "--quiet", "--exchange-period", "0.1",
                       "--packet-loss", "0.4", "--max-losses", "2", "--jitter", "0.02", "--rho-mismatch", "0.01"])
    assert a.func(a) == 0
    run = netsim.load_run(out)
    ex = run.meta["delay"]
    assert ex["kind"] == "SampledExchange" and ex["max_losses"] == 2 and ex["seed"] == 0
    assert run.meta["tau_bound"] == pytest.approx(0.45 + 0.02 + 3 * 0.1)
    assert run.tau.max() <= run.meta["tau_bound"] and run.meta["controller_rho"] == "own"
    bad = tmp_path / "bad.npz"
    for argv in (["--packet-loss", "0.2"], ["--exchange-period", "0.1", "--packet-loss", "0.2"],
                 ["--exchange-period", "0"], ["--exchange-period", "0.1", "--jitter", "-1"],
                 ["--rho-mismatch", "0.1,0.1"], ["--rho-mismatch", "x"], ["--mismatch-period", "2"],
                 ["--rho-mismatch", "0.1", "--mismatch-period", "0"]):
        a = ap.parse_args(["simulate", "vtol", *argv, "--out", str(bad), "--quiet"])
        assert a.func(a) == 2, argv
    assert not bad.exists()
