"""The analysis options of MATH §9 and the whole-box region, against closed forms and second computations."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

import lpvctrl
from lpvctrl.lmi.analysis import analyze, analyze_controller, certificate_points, max_delay, mismatch_channels
from lpvctrl.lmi.solvers import Infeasible
from lpvctrl.model.modal import open_loop_delay_system
from lpvctrl.model.plantfile import example_path, plant_from_dict

#: relative accuracy of the interior-point optima on these problems: comparisons of two different
#: problems' optima (a restriction must not be lower) hold only to it. Measured: on the same
#: unicycle whole-box problem Clarabel reports "optimal" at 0.1358, SDPA a numpy-verified 0.1318.
SOLVER_REL = 0.03


# --- MATH §9.1: Q = 0 ------------------------------------------------------------------------
def test_any_delay_rate_scalar_closed_form():
    """x' = -x(t - tau(t)). With Q = 0 the LMI reads [[-R, R - P], [R - P, (tau^2 - 1) R]] < 0 after
    the Schur step, feasible iff tau_bar < 1 (P = R). Myshkis' 3/2 theorem gives the true bound for
    delays of any rate, 1.5; the Q > 0 (constant delay) functional certifies sqrt(2)."""
    tau_any = max_delay([[0.0]], [[-1.0]], hi=3.0, tol=1e-4, delay_rate="any")
    assert tau_any == pytest.approx(1.0, abs=2e-4)
    assert tau_any < 1.5
    tau_const = max_delay([[0.0]], [[-1.0]], hi=3.0, tol=1e-4)
    assert tau_const > tau_any + 0.3  # Q > 0 buys the constant-delay margin sqrt(2)


def test_delay_rate_bound_between_constant_and_any():
    """|tau_dot| <= d interpolates: the certified delay margin decreases in d, from sqrt(2) (d = 0)
    towards the any-rate value 1 (an independent check of the tau_dot = d worst case)."""
    taus = [max_delay([[0.0]], [[-1.0]], hi=3.0, tol=2e-3, delay_rate=d) for d in (0.0, 0.5, 0.9)]
    assert taus[0] == pytest.approx(np.sqrt(2), abs=3e-3)
    assert taus[0] > taus[1] > taus[2] >= 1.0 - 3e-3


def test_delay_rate_option_errors(unicycle):
    c = lpvctrl.published_controller("unicycle")
    with pytest.raises(ValueError, match=r"delay_rate: expected 'grad', 'any' or a bound"):
        analyze_controller(unicycle, c, unicycle.box.grid(2), delay_rate="fast")
    with pytest.raises(ValueError, match=r"delay_rate: expected"):
        analyze_controller(unicycle, c, unicycle.box.grid(2), delay_rate=1.0)


# --- MATH §9.2: rate = inf -------------------------------------------------------------------
def _unicycle_with(**par):
    d = tomllib.loads(example_path("unicycle").read_text())
    d["parameters"].update(par)
    return plant_from_dict(d)


def test_plant_file_accepts_rate_inf(tmp_path):
    text = example_path("unicycle").read_text().replace("rate = [5.0, 5.0]", "rate = [inf, 5.0]")
    assert "rate = [inf, 5.0]" in text
    f = tmp_path / "u.toml"
    f.write_text(text)
    p = lpvctrl.load_plant(f)
    assert np.isinf(p.box.rate[0]) and p.box.rate[1] == 5.0
    rv = p.box.rate_vertices()
    assert rv.shape == (2, 2) and np.all(rv[:, 0] == 0)  # the inf rate enters no LMI
    with pytest.raises(ValueError, match=r"parameters\.rate"):
        _unicycle_with(rate=[float("nan"), 5.0])


def _rate_inf_drops_P_and_bounds_the_finite_rates(with_rate, ctrl, finite_rate):
    pts = certificate_points(with_rate(finite_rate).box, 2)
    g = {}
    for rate in (finite_rate, 1e4, float("inf")):
        r = analyze_controller(with_rate(rate), ctrl, pts)
        assert r.max_eig < 0
        g[rate] = r.gamma
        if np.isinf(rate):
            assert not np.any(r.P[1])
    # the restriction P_1 = 0 can only raise the optimum; Clarabel's optima are accurate to a few
    # per cent on these problems (on the unicycle box it stops at 0.1358 where SDPA verifies 0.1318)
    assert g[float("inf")] >= g[finite_rate] * (1 - SOLVER_REL)
    assert g[1e4] == pytest.approx(g[float("inf")], rel=SOLVER_REL)


def test_rate_inf_drops_P_and_bounds_the_finite_rates_small_plant(synth_toy_delay):
    """rate = inf on rho1: P independent of rho1 (exactly), gamma >= the rate-2 value, and the
    rate-bounded code path converges to it as the bound grows (a second computation). On the
    long-delay one-state plant of tests/data with a constant delay (an infinite rate on rho1 needs
    tau independent of rho1): gamma 1.211 at rate 2, 1.214 at rate 1e4 and inf. The unicycle's
    version (9 s) is slow."""
    d = tomllib.loads((Path(__file__).parent / "data" / "toy_delay.toml").read_text())
    d["delay"]["grad"] = [0.0]

    def with_rate(rate):
        d["parameters"]["rate"] = [rate]
        return plant_from_dict(d)

    _rate_inf_drops_P_and_bounds_the_finite_rates(with_rate, synth_toy_delay.controller, 2.0)


@pytest.mark.slow
def test_rate_inf_drops_P_and_bounds_the_finite_rates(synth_unicycle):
    """The same on the unicycle (rate 5 on rho1)."""
    _rate_inf_drops_P_and_bounds_the_finite_rates(lambda rate: _unicycle_with(rate=[rate, 5.0]),
                                                  synth_unicycle.controller, 5.0)


def test_rate_inf_delay_dependence_is_an_error(synth_unicycle):
    """tau depends on rho2; rate = inf on rho2 makes tau_dot unbounded: an error unless delay_rate='any'."""
    p = _unicycle_with(rate=[5.0, float("inf")])
    ctrl = synth_unicycle.controller
    with pytest.raises(ValueError, match=r"delay\.grad: tau depends on \['rho2'\], whose rate bound is inf"):
        analyze_controller(p, ctrl, p.box.grid(2))
    r = analyze_controller(p, ctrl, region="box", delay_rate="any")
    assert r.max_eig < 0 and not np.any(r.P[2]) and not np.any(r.Q)


# --- the whole-box region --------------------------------------------------------------------
def _rotation(rho, lam):
    """x' = [[-0.1, rho], [-rho, -0.1]] x + [1; 0] w, z = x1: frozen H-inf norm 10 at rho = 0 and
    5.02 at rho = +-1 (|(0.1 + j)/((0.1 + j)^2 + 1)| at its peak)."""
    A = np.array([[-0.1, rho[0]], [-rho[0], -0.1]])
    return open_loop_delay_system(A, np.zeros((2, 2)), B=[[1.0], [0.0]], C=[[1.0, 0.0]])


def _frozen_peak(rho):
    w = np.linspace(0, 3, 300001)
    s = 1j * w
    return float(np.max(np.abs((s + 0.1) / ((s + 0.1) ** 2 + rho ** 2))))


def test_whole_box_closed_form():
    """Frozen parameters (rate 0): a 2-point grid certifies only the vertices (5.02, the frozen
    peak there); the whole box must cover rho = 0, whose frozen norm is 10 = 1/0.1, and P = p I
    attains it (with P = p I the skew part cancels and the LMI is that of 1/(s + 0.1))."""
    rv = np.zeros((1, 1))
    grid = analyze(_rotation, np.array([[-1.0], [1.0]]), rv, (0.0,), 0.0)
    assert grid.gamma == pytest.approx(_frozen_peak(1.0), rel=1e-3)
    box = analyze(_rotation, None, rv, (0.0,), 0.0, region="box", box=([-1.0], [1.0]))
    assert box.gamma == pytest.approx(10.0, rel=1e-3)
    assert box.box_bound < 0 and box.fine_max_eig < 0 and box.max_eig < 0
    assert box.gamma >= _frozen_peak(0.0) * (1 - 1e-6)


def test_whole_box_refuses_a_loop_bad_between_grid_points():
    """A = [[0.5, rho], [-rho, -1]]: det = rho^2 - 0.5, so the loop is stable at rho = +-1 but
    unstable for |rho| < 0.707. The vertex grid certifies it; the whole-box check refuses."""
    def system(rho, lam):
        return open_loop_delay_system([[0.5, rho[0]], [-rho[0], -1.0]], np.zeros((2, 2)), B=np.eye(2), C=np.eye(2))

    rv = np.zeros((1, 1))
    grid = analyze(system, np.array([[-1.0], [1.0]]), rv, (0.0,), 0.0)
    assert grid.max_eig < 0 and np.isfinite(grid.gamma)
    assert max(np.linalg.eigvals([[0.5, 0.0], [0.0, -1.0]]).real) > 0  # unstable in between
    with pytest.raises(Infeasible):
        analyze(system, None, rv, (0.0,), 0.0, region="box", box=([-1.0], [1.0]))


def test_box_needs_an_affine_loop():
    def system(rho, lam):
        return open_loop_delay_system([[-1.0 - rho[0] ** 2]], [[0.0]], B=[[1.0]], C=[[1.0]])

    with pytest.raises(ValueError, match=r"region='box': the closed loop is not affine in rho"):
        analyze(system, None, np.zeros((1, 1)), (0.0,), 0.0, region="box", box=([-1.0], [1.0]))


# --- the examples: today's values, the box, Q = 0 --------------------------------------------
#: gridded gamma of the examples' synthesised controllers: 0.1279 (unicycle) is what SDPA finds on
#: the Schur form and both solvers on the reduced form (test_reduced_form_is_theta_het); the 0.1348
#: reported before the reduced form was Clarabel stopping early on the Schur form
@pytest.mark.parametrize("fixture,grid_ref", [("synth_unicycle", 0.1279), ("synth_vtol", 3.796)])
def test_examples_box_between_grid_and_claim(request, fixture, grid_ref):
    """The default options reproduce the gridded gamma; the whole-box gamma (the headline)
    lies between it and the synthesis's own gamma, and is the controller's guarantee."""
    res = request.getfixturevalue(fixture)
    cert = res.certificate
    assert cert.gamma_grid == pytest.approx(grid_ref, rel=0.01)
    assert cert.gamma_grid <= cert.gamma_certified * (1 + SOLVER_REL)
    assert cert.gamma_certified <= res.controller.info["gamma_claimed"]
    assert res.controller.gamma == cert.gamma_certified
    assert cert.coverage.region == "whole box"


@pytest.mark.slow
@pytest.mark.parametrize("fixture,math_value", [("synth_unicycle", 0.470), ("synth_vtol", 3.825)])
def test_q_zero_costs_gamma(request, fixture, math_value):
    """Q = 0 covers more (any delay rate), so its gamma is >= the Q > 0 value on the same grid.
    VTOL reproduces MATH §9.3's 3.825. For the unicycle MATH reports 0.470: that is a stalled
    Clarabel solve (status optimal_inaccurate); SDPA finds a numpy-verified 0.216 on the same
    problem, so the value certified here must be valid and no larger than MATH's."""
    res = request.getfixturevalue(fixture)
    plant = lpvctrl.load_plant(res.controller.plant_name)
    pts = certificate_points(plant.box, 2)
    g_q = analyze_controller(plant, res.controller, pts).gamma
    r0 = analyze_controller(plant, res.controller, pts, delay_rate="any")
    assert r0.max_eig < 0 and not np.any(r0.Q)
    assert r0.gamma >= g_q * (1 - 1e-4)
    if plant.name == "vtol":
        assert r0.gamma == pytest.approx(math_value, rel=0.01)
    else:
        assert r0.gamma <= math_value


# --- MATH §9.3: mismatch ---------------------------------------------------------------------
def test_mismatch_channels_are_the_rho_coefficients(unicycle, synth_unicycle):
    """G_j is the rho_j-coefficient of the closed loop; with a common controller only the plant's
    rows move (for the unicycle: A1's rho1 coefficient [[0, 1], [-1, 0]] in the x rows)."""
    ctrl = synth_unicycle.controller
    common = mismatch_channels(unicycle, ctrl, [1.0, 0.0], "common")[0]
    G = common.G[0.0]
    n = unicycle.n
    np.testing.assert_allclose(G[:n, :n], [[0.0, 1.0], [-1.0, 0.0]], atol=1e-12)
    assert not np.any(G[n:])
    own = mismatch_channels(unicycle, ctrl, [1.0, 0.0], "own")[0]
    np.testing.assert_allclose(own.G[2.0][n:2 * n, n:2 * n], ctrl.gains["Ma"][1], atol=1e-12)
    with pytest.raises(ValueError, match=r"mismatch: expected 2 finite bounds >= 0"):
        mismatch_channels(unicycle, ctrl, [1.0], "own")


def _mismatch_continuous_and_monotone(plant, ctrl):
    e = np.eye(plant.s)[0]  # the mismatch on the first parameter
    g0 = analyze_controller(plant, ctrl, region="box").gamma
    kw = dict(region="box", controller_rho="own")
    g_tiny = analyze_controller(plant, ctrl, mismatch=1e-6 * e, **kw).gamma
    assert g_tiny == pytest.approx(g0, rel=SOLVER_REL)
    g_half = analyze_controller(plant, ctrl, mismatch=0.5 * e, **kw)
    g_one = analyze_controller(plant, ctrl, mismatch=1.0 * e, **kw)
    assert g_half.max_eig < 0 and g_one.max_eig < 0 and g_one.box_bound < 0
    assert g0 * (1 - SOLVER_REL) <= g_half.gamma <= g_one.gamma * (1 + SOLVER_REL)
    g_scalar = analyze_controller(plant, ctrl, mismatch=1.0 * e, multiplier="scalar", **kw).gamma
    assert g_one.gamma <= g_scalar * (1 + SOLVER_REL)


def test_mismatch_continuous_and_monotone_small_plant(toy, synth_toy):
    """dbar -> 0 with the channel active reproduces the nominal gamma; gamma(dbar) is
    non-decreasing; the full multiplier is never worse than MATH's scalar one. On the one-state
    plant of tests/data (3 s); the unicycle's version (74 s under load) is under slow."""
    _mismatch_continuous_and_monotone(toy, synth_toy.controller)


@pytest.mark.slow
def test_mismatch_continuous_and_monotone(unicycle, synth_unicycle):
    """The same on the unicycle."""
    _mismatch_continuous_and_monotone(unicycle, synth_unicycle.controller)


# --- the reduced form against Theta_het ------------------------------------------------------
@pytest.mark.parametrize("region", ["grid", "box"])
def test_reduced_form_is_theta_het(synth_unicycle, region):
    """form="reduced" (z and s blocks eliminated, LKF scaled by gamma, mu = gamma^2) is the same
    condition as Theta_het: the same optimum on the same problem (SDPA, both forms, a second
    computation), and the returned LKF, mapped back, satisfies Theta_het itself (numpy)."""
    from lpvctrl.lmi.analysis import theta_blocks
    from lpvctrl.model.modal import closed_loop

    plant = lpvctrl.load_plant("unicycle")
    ctrl = synth_unicycle.controller
    pts = plant.box.vertices() if region == "grid" else None
    red = analyze_controller(plant, ctrl, pts, region=region, solver="SDPA", fallback=())
    sch = analyze_controller(plant, ctrl, pts, region=region, solver="SDPA", fallback=(), form="schur")
    assert red.form == "reduced" and sch.form == "schur"
    assert red.max_eig < 0 and red.schur_max_eig < 0 and sch.max_eig < 0
    assert red.gamma == pytest.approx(sch.gamma, rel=SOLVER_REL)
    # Theta_het at the reduced solution, evaluated here from the returned P, Q, R and gamma
    tdot = lambda rd: float(rd @ plant.delay.grad)  # noqa: E731
    worst = -np.inf
    for rho in plant.box.vertices():
        P = red.P[0] + sum(r * Pj for r, Pj in zip(rho, red.P[1:]))
        for rd in plant.box.rate_vertices():
            dP = sum(v * Pj for v, Pj in zip(rd, red.P[1:]))
            for lam in plant.lam_range:
                T = theta_blocks(closed_loop(plant, ctrl.at(rho), rho, lam), P, dP, red.Q, red.R, red.gamma,
                                 plant.delay.tau_bar, tdot(rd))
                worst = max(worst, float(np.linalg.eigvalsh(0.5 * (T + T.T))[-1]))
    assert worst < 0


def _reduced_form_with_mismatch_channel(plant, ctrl, mismatch):
    pts = plant.box.vertices()
    kw = dict(region="grid", solver="SDPA", fallback=(), mismatch=mismatch)
    red = analyze_controller(plant, ctrl, pts, **kw)
    sch = analyze_controller(plant, ctrl, pts, form="schur", **kw)
    assert red.max_eig < 0 and red.schur_max_eig < 0 and sch.max_eig < 0
    assert red.gamma == pytest.approx(sch.gamma, rel=SOLVER_REL)
    nominal = analyze_controller(plant, ctrl, pts, region="grid", solver="SDPA", fallback=())
    assert red.gamma >= nominal.gamma * (1 - SOLVER_REL)  # the channel only adds uncertainty


def test_reduced_form_with_mismatch_channel_small_plant(toy_delay, synth_toy_delay):
    """The mismatch channel's p and q blocks survive the reduction (Lx, Lz join the eliminated
    rows): the same optimum as Theta_het with the channel, and Theta_het < 0 at the solution. On
    the long-delay one-state plant of tests/data (1.445 in both forms with dbar 0.3, 1.297 without);
    the unicycle's version (8 s) is slow."""
    _reduced_form_with_mismatch_channel(toy_delay, synth_toy_delay.controller, [0.3])


@pytest.mark.slow
def test_reduced_form_with_mismatch_channel(unicycle, synth_unicycle):
    """The same on the unicycle (dbar 1 on rho1)."""
    _reduced_form_with_mismatch_channel(unicycle, synth_unicycle.controller, [1.0, 0.0])


def test_reduced_form_falls_back_to_theta_het_on_the_published_vtol_gains():
    """The published VTOL gains (gamma 10.5): the reduced form's scaling defeats SDPA (it reports
    infeasible); the default form then solves Theta_het and reproduces the published 10.5 (MATH
    §5.3's value on its 11-point grid, here on the whole box: the default suite's check of it; the
    grid's own, tests/test_analysis.py, is slow)."""
    from lpvctrl.paper import published_controller

    plant = lpvctrl.load_plant("vtol")
    ctrl = published_controller("vtol")
    r = analyze_controller(plant, ctrl, region="box", solver="SDPA", fallback=())
    assert r.max_eig < 0 and r.box_bound < 0
    assert r.gamma == pytest.approx(10.5, rel=0.01)
    if r.form == "schur":  # the fallback ran: the reduced form alone must then have failed
        with pytest.raises(Infeasible):
            analyze_controller(plant, ctrl, region="box", solver="SDPA", fallback=(), form="reduced-only")
