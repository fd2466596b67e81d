"""The falsifier: frozen peak against an independent formula, admissible signals by construction,
the finite-horizon ratio bracketed by the frozen peak, a real search, and a counterexample."""

import copy
import importlib.util
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("dask.distributed")
# found, not imported: collection (in each xdist worker) does not pay their import (~1-3 s each)
pytestmark = pytest.mark.skipif(any(importlib.util.find_spec(m) is None for m in ("cma",)),
                                reason="needs cma")

from lpvctrl.campaign.falsify import SignalSpace, evaluate, falsify, frozen_peak, signals  # noqa: E402
from lpvctrl.model.modal import closed_loop  # noqa: E402
from lpvctrl.netsim.network import controller_for  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def _each_frozen_peak_once():
    """falsify() starts with two frozen-peak sweeps (2 + 3 s for the unicycle); the three searches
    below are on the same gains (the published unicycle's; the fake file only claims another gamma),
    so each sweep is computed once in this module and handed out again. frozen_peak itself is tested
    against an independent formula above and below (test_frozen_peak_is_the_dc_gain_for_vtol, the
    seed ratio), through the module's own import, not this memo."""
    import hashlib

    import lpvctrl.campaign.falsify as F

    real, memo = F.frozen_peak, {}

    def key(plant, ctrl, lams, n_rho):
        h = hashlib.sha256(repr((plant.name, plant.box.lower.tolist(), plant.box.upper.tolist())).encode())
        for name in sorted(ctrl.gains):
            h.update(name.encode() + np.ascontiguousarray(ctrl.gains[name], float).tobytes())
        return h.hexdigest(), None if lams is None else tuple(np.asarray(lams, float).ravel()), n_rho

    def once(plant, ctrl, lams=None, n_rho: int = 9):
        k = key(plant, ctrl, lams, n_rho)
        if k not in memo:
            memo[k] = real(plant, ctrl, lams=lams, n_rho=n_rho)
        return copy.deepcopy(memo[k])

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(F, "frozen_peak", once)
        yield


@pytest.fixture(scope="module")
def vtol_pub(vtol):
    return vtol, controller_for("published", vtol)


@pytest.fixture(scope="module")
def uni_pub(unicycle):
    return unicycle, controller_for("published", unicycle)


def test_frozen_peak_is_the_dc_gain_for_vtol(vtol_pub):
    p, c = vtol_pub
    fz = frozen_peak(p, c)
    assert fz["omega"] == 0.0 and fz["lam"] == pytest.approx(2.0) and fz["abscissa"] < 0
    rho = np.array(fz["rho"])
    cl = closed_loop(p, c.at(rho), rho, 2.0)
    G0 = (cl.C1 + cl.C2) @ np.linalg.solve(-(cl.A1 + cl.A2), cl.B) + cl.D  # steady state of the DDE
    assert fz["peak"] == pytest.approx(np.linalg.svd(G0, compute_uv=False)[0], rel=1e-12)
    assert fz["peak"] <= 10.5  # the paper's gamma for the published gains (and our certificate's 10.499)


def _space(plant, m, N, T=4.0):
    return SignalSpace("vtol" if plant.name == "vtol" else "unicycle", "published", N, plant.nw, m,
                       tuple(map(float, plant.box.lower)), tuple(map(float, plant.box.upper)),
                       tuple(map(float, plant.box.rate)), T, omega_scale=2.0)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-4, 4), min_size=32, max_size=32))
def test_decoded_signals_are_admissible(unicycle, theta):
    sp = _space(unicycle, unicycle.patterns.m, unicycle.patterns.N)
    theta = np.array(theta[: sp.dim])
    sched, sw, dist, energy = signals(sp, theta, 0.01)
    t = np.linspace(0, sp.T, 801)
    r, d = sched.sample(t)
    box = unicycle.box
    assert np.all(r >= box.lower - 1e-12) and np.all(r <= box.upper + 1e-12)
    assert np.all(np.abs(d) <= box.rate * (1 + 1e-12))
    assert set(np.unique(sw.sigma(t))) <= set(range(unicycle.patterns.m))
    if energy > 0:  # unit energy on the step grid (trapezoid)
        w = dist.bind(sp.N, sp.nw)
        tg = 0.01 * np.arange(401)
        sq = np.array([np.sum(w(x) ** 2) for x in tg])
        assert 0.01 * (sq.sum() - 0.5 * (sq[0] + sq[-1])) == pytest.approx(1.0, rel=1e-9)


def test_seed_ratio_is_bracketed_by_the_frozen_peak(uni_pub):
    # from zero state over a finite horizon the gain of the frozen loop cannot exceed its H-inf
    # norm; with the worst direction and the mode's eigenvector it comes close
    p, c = uni_pub
    fz = frozen_peak(p, c)
    from lpvctrl.campaign.falsify import _net_for

    _, net = _net_for("unicycle", "published")
    sp = SignalSpace("unicycle", "published", net.N, net.nw, net.m, tuple(map(float, p.box.lower)),
                     tuple(map(float, p.box.upper)), tuple(map(float, p.box.rate)), 10.0, omega_scale=2.0)
    k, v = next((k, np.linalg.eigh(P.toarray())[1][:, j]) for k, P in enumerate(net.patterns)
                for j, e in enumerate(np.linalg.eigh(P.toarray())[0]) if abs(e - fz["lam"]) < 1e-8)
    r = evaluate(sp, sp.seed_theta(fz["rho"], k, v, fz["direction"], fz["omega"]))
    assert 0.95 * fz["peak"] <= r <= fz["peak"] * (1 + 1e-6)


def test_search_within_budget_and_replay(tmp_path, client):
    res = falsify("unicycle", "published", budget=12, out=tmp_path / "f.json", duration=5.0, gamma_source="none",
                  client=client, progress=False)
    assert res["simulations"] <= 12 and not res["counterexample"]
    # the search ranks at its own step (twice the default where the integrator accepts it) and never
    # loses its seeded start; the reported value is the best point again at the default step
    assert res["search_step"] in (res["step"], 2 * res["step"])
    assert res["gamma_found_search_step"] >= res["history"][0]["best"] > 0
    assert res["gamma_found"] == pytest.approx(res["gamma_found_search_step"], rel=1e-3)
    assert res["gamma_found"] <= 0.7311  # the certified gamma of the published unicycle gains (README, MATH §5.6)
    saved = json.loads((tmp_path / "f.json").read_text())
    assert saved["gamma_found"] == res["gamma_found"]
    from lpvctrl.netsim.network import load_run

    assert load_run(res["replay"]).gain == pytest.approx(res["gamma_found"], rel=1e-12)
    assert res["integration_error"] < 1e-3 * res["gamma_found"]


def test_the_search_stops_when_it_stops_gaining(tmp_path, client):
    """patience: generations in a row that raise the best ratio by less than 0.1 % end the search
    long before a large budget; the result says why it stopped."""
    res = falsify("unicycle", "published", budget=400, out=tmp_path / "f.json", duration=1.0, gamma_source="none",
                  client=client, progress=False, patience=1)
    assert res["stopped"] != "budget" and res["simulations"] < 400
    gens = [h["best"] for h in res["history"]]
    assert gens[-1] <= gens[-2] * (1 + 1e-3) or res["stopped"].startswith("CMA-ES")
    assert "stopped: " in res["summary"]
    with pytest.raises(ValueError, match="--patience: expected an integer >= 0"):
        falsify("unicycle", "published", budget=10, out=tmp_path / "g.json", patience=-1, client=client)


def test_a_false_certificate_is_caught(tmp_path, uni_pub, client, capsys):
    """`lpvctrl falsify` (in process, on the session's Dask cluster through --scheduler) on a
    controller file that claims 0.3 for the published unicycle gains (certified 0.731, frozen peak
    0.657): a counterexample, exit status 1, the replay kept."""
    import dataclasses

    from lpvctrl.app.cli import main

    _, c = uni_pub
    fake = dataclasses.replace(c, gamma=0.3, info={"certificate": {"passed": True, "gamma_certified": 0.3}})
    fake.save(tmp_path / "fake.json")
    code = main(["falsify", "unicycle", "--controller", str(tmp_path / "fake.json"), "--gamma", "controller",
                 "--budget", "6", "--duration", "4", "--scheduler", client.scheduler.address,
                 "--out", str(tmp_path / "f.json"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1, err[-2000:]
    assert "COUNTEREXAMPLE" in err and (tmp_path / "f.worst.npz").is_file()
    res = json.loads((tmp_path / "f.json").read_text())
    assert res["counterexample"] and res["gamma_found"] > 0.3 + res["integration_error"]
    assert not math.isnan(res["gamma_found"])


def test_the_search_step_doubles_only_inside_what_the_integrator_accepts():
    from types import SimpleNamespace

    from lpvctrl.campaign.falsify import search_step

    def net(r, tau_bar):
        return SimpleNamespace(stiffness=lambda: r, plant=SimpleNamespace(delay=SimpleNamespace(tau_bar=tau_bar)))

    assert search_step(net(10.0, 0.45), 0.05) == 0.1  # 2 h r = 1 <= 2.5 and 2 h <= tau_bar / 4
    assert search_step(net(10.0, 0.3), 0.05) == 0.05  # 2 h = 0.1 > tau_bar / 4 = 0.075: the buffer
    assert search_step(net(30.0, 0.45), 0.05) == 0.05  # 2 h r = 3 > 2.5: RK4's stability region
