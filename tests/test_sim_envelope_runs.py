"""Physics runs against their certificates: the physical controllers keep the default scenarios
inside their envelopes, stress scenarios leave them (the monitor can fail), the first-round
controllers' runs were never inside, and the run JSON says so."""

from __future__ import annotations

import json

import numpy as np
import pytest

import lpvctrl
from sim import closedloop, demo
from sim.closedloop import physical_controller, run_scenario, summarize

pytestmark = pytest.mark.slow  # each session synthesises and certifies both physical controllers


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def uni(cache):
    return physical_controller("unicycle", cache_dir=cache)


@pytest.fixture(scope="module")
def vtol(cache):
    return physical_controller("vtol", cache_dir=cache)


def test_physical_certificates_cover_what_the_runs_need(uni, vtol):
    for (ctrl, plant), mismatch in ((uni, [0.0]), (vtol, [0.03])):
        cov = ctrl.info["certificate"]["coverage"]
        assert ctrl.info["certificate"]["passed"] and cov["region"] == "whole box"
        assert cov["delay_rate"] == "any" and list(cov["mismatch"]) == mismatch
        assert ctrl.gamma == ctrl.info["certificate"]["gamma_certified"]
    # the VTOL's hold and mismatch certificate costs gamma over its start's (no hold, delta_bar = 0)
    ctrl, _ = vtol
    assert ctrl.info["certificate_start"]["gamma_certified"] < ctrl.gamma


def test_unicycle_certified_run_inside_and_large_push_outside(uni):
    ctrl, plant = uni
    tr = run_scenario("unicycle", ctrl, 5, 6.0, plant=plant)
    env = tr.envelope
    assert env["inside"] and env["fraction_inside"] == 1.0, env["left"]
    assert tr.exchange["kind"] == "SampledExchange" and tr.exchange["period"] == 0.05
    # the age of the sample in use: a sawtooth between transport + one period and the bound
    assert tr.age.max() == pytest.approx(0.02 + 0.05, abs=1e-9) and tr.age.min() >= 0.02 + 0.01 - 1e-9
    assert env["quantities"]["age_rate"]["max"] == pytest.approx(1.0)
    # the series the video overlay reads, per control period
    assert tr.envelope_series["inside"].shape == tr.t.shape and tr.envelope_series["inside"].all()
    assert tr.envelope_series["violations"].shape == (tr.t.size, len(tr.envelope_series["names"]))
    tr = run_scenario("unicycle", ctrl, 5, 6.0, plant=plant, push_force=(0.0, 1500.0))
    assert not tr.envelope["inside"] and "actuator_demand" in tr.envelope["left"]
    t_push = tr.events["push_window"][0]
    assert tr.envelope["first_exit"] >= t_push  # inside until the push
    viol = tr.envelope_series["violations"][:, tr.envelope_series["names"].index("actuator_demand")]
    assert not viol[tr.t < t_push].any() and viol.any()


def test_unicycle_lost_rounds_beyond_the_certificate_leave_it(uni):
    """K = 3 losses in a row make the age 0.02 + 4 x 0.05 = 0.22 s > tau_bar = 0.15 s; K = 1
    (with jitter) stays inside."""
    from sim.exchange import exchange_profile

    ctrl, plant = uni
    tr = run_scenario("unicycle", ctrl, 4, 6.0, plant=plant, exchange=exchange_profile(0.05, None, 0.5, 3, 0.0, 2))
    assert tr.envelope["left"] == ["age"] and tr.age.max() > 0.15
    tr = run_scenario("unicycle", ctrl, 4, 6.0, plant=plant, exchange=exchange_profile(0.05, None, 0.3, 1, 0.02, 2))
    assert tr.envelope["inside"] and 0.1 < tr.age.max() <= 0.15
    assert tr.exchange["rounds_lost"] > 0


def test_vtol_certified_run_inside_and_large_gust_outside(vtol):
    ctrl, plant = vtol
    tr = run_scenario("vtol", ctrl, 4, 10.0, plant=plant)
    q = tr.envelope["quantities"]
    assert tr.envelope["inside"], tr.envelope["left"]
    assert 0.005 < q["mismatch[rho]"]["max"] <= 0.03  # the gust is felt, inside delta_bar
    np.testing.assert_allclose(tr.rho_bar, 0.6825)  # the controllers' common trim
    tr = run_scenario("vtol", ctrl, 4, 10.0, plant=plant, gust_wind=(0.0, 8.0))
    assert tr.envelope["left"] == ["mismatch[rho]"]
    assert tr.envelope["quantities"]["mismatch[rho]"]["max"] > 0.03


def test_first_round_controllers_were_never_inside():
    """The label printed on the first-round runs was not true of them: the published unicycle
    gains see the yaw-rate spikes (rate 5 rad/s^2 certified) and the per-agent yaw rates."""
    ctrl = lpvctrl.published_controller("unicycle")
    tr = run_scenario("unicycle", ctrl, 5, 6.0)
    left = set(tr.envelope["left"])
    assert {"rho_rate[rho1]", "controller_mismatch[rho1]"} <= left
    assert tr.envelope["quantities"]["rho_rate[rho1]"]["max"] > 20


def test_closedloop_cli_default_is_the_physical_controller(cache, tmp_path, monkeypatch, uni):
    monkeypatch.setenv("LPVCTRL_CACHE_DIR", str(cache))
    out = tmp_path / "C.json"
    assert closedloop.main(["unicycle", "--agents", "3", "--seconds", "2", "--out", str(out)]) == 0
    summ = json.loads(out.read_text())
    env = summ["envelope"]
    assert env["inside"] is True and env["certificate"]["plant"] == "unicycle_physical"
    assert env["certificate"]["delay_rate"] == "inf"  # any delay rate
    assert np.asarray(summ["series"]["rho"]).shape[1:] == (3, 1)
    assert "controller_hold_on_u" not in summ["not_covered"] and summ["label"] == "certified"
    out = tmp_path / "S.json"
    assert closedloop.main(["unicycle", "--agents", "3", "--seconds", "5", "--push", "1500", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["envelope"]["inside"] is False
    assert closedloop.main(["vtol", "--published", "--seconds", "1", "--push", "10"]) == 2  # no push on a VTOL


def test_demo_exits_1_when_a_certified_run_leaves(cache, tmp_path, monkeypatch, uni):
    """The main job checks every certified run; one made to leave (a 1500 N push as its default)
    turns the exit code to 1 and is named."""
    import shutil

    from sim.robots import get

    r = get("unicycle")
    monkeypatch.setattr(type(r), "defaults", dict(r.defaults, demo_cases=[(3, 10.0)]))
    monkeypatch.setattr(type(r), "stress", None)
    monkeypatch.setattr(lpvctrl, "examples_table", lambda *a, **k: ("(paper examples skipped)", {}))
    shutil.copytree(cache, tmp_path / "cache")  # the physical controller, already certified
    real = closedloop.run_scenario

    def pushed(*a, **kw):
        kw.setdefault("push_force", (0.0, 1500.0))
        return real(*a, **kw)

    monkeypatch.setattr(closedloop, "run_scenario", pushed)
    rc = demo.main(["--quick", "--robots", "unicycle", "--no-videos", "--no-figures", "--out", str(tmp_path)])
    times = json.loads((tmp_path / "demo_times.json").read_text())
    assert rc == 1 and times["certified_runs_outside"][0].startswith("unicycle x3")
    assert json.loads((tmp_path / "closedloop_unicycle_3.json").read_text())["label"] == "certified"


def test_physical_certificates_cover_the_hold(uni, vtol):
    """Both physical controllers are certified for the controllers' 10 ms hold (whole box), so no
    run of theirs lists it under not_covered (V-K rounds, where run, never raise gamma)."""
    for ctrl, _ in (uni, vtol):
        assert ctrl.info["certificate"]["coverage"]["hold"] == 0.01
        assert ctrl.info["certificate"]["checks"][0]["name"] == "hold_box"
    gammas = uni[0].info["hold_vk"]["gammas"]
    assert len(gammas) >= 1 and all(b <= a for a, b in zip(gammas, gammas[1:]))
    tr = run_scenario("unicycle", uni[0], 3, 2.0, plant=uni[1])
    assert "controller_hold_on_u" not in tr.not_covered and "controller_hold_on_u" in tr.envelope["covered"]
    assert tr.envelope["quantities"]["control_period"]["inside"]
