"""The model error measured by the fidelity rig and watched by the envelope (issue 19, item 4):
sim.fidelity.model_error_gain against a known answer, the unicycle's rig against its plant
file's declared size, and a run that leaves the measured region."""

from pathlib import Path

import numpy as np
import pytest

import lpvctrl
from sim.loop import _cover_model_error
from sim.lpvfit import lpv_period_step, model_error_gain
from sim.robots.unicycle import MODEL_ERROR_REGION, model_error_samples
from helpers import zero_controller


def test_model_error_gain_known_answer():
    """Samples built with |x_rig - x_lpv| = h (eps0 |(x, u)| + beta0) exactly: the gain is eps0 and
    the residual beta0 (the rest samples, (x, u) = 0, give beta0 alone)."""
    rng = np.random.default_rng(1)
    h, eps0, beta0 = 0.01, 0.7, 0.05
    samples = []
    for k in range(200):
        x, u = (np.zeros(3), np.zeros(1)) if k % 10 == 0 else (rng.normal(size=3), rng.normal(size=1))
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        mag = h * (eps0 * np.linalg.norm(np.r_[x, u]) + beta0) * (1.0 if k % 7 else 0.5)  # some below the bound
        xl = rng.normal(size=3)
        samples.append((x, u, xl + mag * d, xl, {}))
    rep = model_error_gain(samples, h)
    assert rep["gain"] == pytest.approx(eps0, rel=1e-9) and rep["residual"] == pytest.approx(beta0, rel=1e-9)
    assert rep["samples"] == 180 and rep["rest_samples"] == 20
    with pytest.raises(ValueError, match="samples: expected at least one sample with"):
        model_error_gain([(np.zeros(3), np.zeros(1), np.ones(3), np.zeros(3), {})], h)


def test_lpv_period_step_is_the_exact_flow():
    p = lpvctrl.load_plant("unicycle_physical")
    x, u = np.array([0.1, -0.2, 0.3, 0.0]), np.array([0.5, -2.0])
    # two half steps are one step (the flow property), and u = 0, x = 0 stays at rest
    half = lpv_period_step(p, [0.5], lpv_period_step(p, [0.5], x, u, 0.005), u, 0.005)
    np.testing.assert_allclose(half, lpv_period_step(p, [0.5], x, u, 0.01), atol=1e-12)
    assert np.all(lpv_period_step(p, [0.5], np.zeros(4), np.zeros(2), 0.01) == 0)


def test_unicycle_rig_within_the_declared_model_error():
    """The unicycle's physical plant declares the size its certificate covers (measured by
    sim.fidelity over MODEL_ERROR_REGION); a fresh measurement (other samples) stays within it and
    the region the plant file carries is the one the rig measures."""
    p = lpvctrl.load_plant("unicycle_physical")
    me = p.design.model_error
    assert me is not None and me.on == "state" and dict(me.region) == MODEL_ERROR_REGION
    assert "measured by sim.fidelity" in me.how
    rep = model_error_gain(model_error_samples(p, 300, rng=7), 0.01)
    assert rep["samples"] > 50
    assert rep["gain"] <= me.size and rep["residual"] <= me.residual


def test_the_old_rig_departs_far_beyond_the_declared_size():
    """The rig as it was (MuJoCo's implicitfast integrator, which makes the 10 ms servos 11 ms ones)
    is measured far outside the declared size: the measurement can fail."""
    import mujoco

    import sim.robots.unicycle as uni

    p = lpvctrl.load_plant("unicycle_physical")
    orig = uni.UnicycleOrbit.__init__

    def implicit(self, *a, **kw):
        orig(self, *a, **kw)
        self.model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    uni.UnicycleOrbit.__init__ = implicit
    try:
        rep = model_error_gain(model_error_samples(p, 150, rng=3), 0.01)
    finally:
        uni.UnicycleOrbit.__init__ = orig
    assert rep["gain"] > 100 * p.design.model_error.size



def test_run_inside_the_region_is_covered_and_outside_it_is_not():
    """A coverage with the plant file's model error: the short run stays in the measured region
    (the model-error entries move to covered, the residual is listed); the same run against a
    region with a yaw-rate bound below the orbit's leaves it and nothing moves."""
    from sim.closedloop import simulate
    from sim.envelope import coverage_of
    from sim.exchange import default_exchange
    from sim.robots import get

    p = lpvctrl.load_plant("unicycle_physical")
    c = zero_controller(p)
    me = p.design.model_error.to_dict()
    out = {}
    for name, region in (("measured", me["region"]), ("tight", dict(me["region"], yaw_rate_rad_s=0.01))):
        cov = dict(coverage_of(c, p), model_error=dict(me, region=region), hold=0.01)
        agents = get("unicycle").scenario(3, p, push_start=5.0)
        out[name] = simulate(agents, c, p, 0.4, exchange=default_exchange(0), coverage=cov)
    ok, tight = out["measured"], out["tight"]
    q = ok.envelope["quantities"]
    assert all(q[f"model_error_region[{k}]"]["inside"] for k in me["region"])
    cov_me = ok.envelope["covered"]["model_error"]
    assert cov_me["run_inside_region"] and "hand_velocity_model_error" in cov_me["measured_in_run"]
    assert "hand_velocity_model_error" not in ok.not_covered
    assert ok.not_covered["model_error_residual"]["largest_rate_error"] == me["residual"]
    # the one-period error of the lag model in the run is far below the 0.257 m/s of the rig as it was
    assert cov_me["measured_in_run"]["hand_velocity_model_error"]["largest_error_m_s"] < 0.01
    assert "model_error_region[yaw_rate_rad_s]" in tight.envelope["left"]
    assert "hand_velocity_model_error" in tight.not_covered and "model_error" not in tight.envelope["covered"]


def test_cover_model_error_without_a_region_moves_nothing():
    env = {"quantities": {}, "covered": {}}
    unc = {"hand_velocity_model_error": {"largest_error_m_s": 0.1}}
    _cover_model_error({"model_error": {"size": 0.1, "region": None, "residual": 0.0}}, env, unc,
                       ("hand_velocity_model_error",))
    assert "hand_velocity_model_error" in unc and env["model_error"]["run_inside_region"] is False


def test_vtol_model_error_is_measured_and_zero_at_trim():
    """The VTOL's measurement (measured only, its certificate is not solved with it): trim is exact
    (residual 0: every rest sample is a trimmed flight), and the gain is positive (the body-axis
    rotation by the pitch angle is not in the LPV model) and finite."""
    from sim.model_error import vtol_model_error_samples

    # the aerodynamic plant (n = 4): the shipped one has the rotor lag's states, which the sampler does
    # not set (vtol_model_error_report says so for it)
    p = lpvctrl.load_plant(Path(__file__).parent / "data" / "vtol_physical_norotor.toml")
    rep = model_error_gain(vtol_model_error_samples(p, 150, rng=2), 0.01)
    assert rep["residual"] < 1e-9 and rep["rest_samples"] > 0
    assert 0.01 < rep["gain"] < 100
    # a sample at small pitch and small inputs departs less, per unit (x, u), than the worst one
    small = model_error_gain(vtol_model_error_samples(p, 150, rng=2, region={
        "x1_ft_s": 1.0, "x2_ft_s": 1.0, "x3_deg_s": 1.0, "x4_deg": 1.0, "u1": 0.2, "u2": 0.2}), 0.01)
    assert small["gain"] < rep["gain"]
