"""Campaign specs, tasks, the results store and the runner (a local Dask cluster of one worker)."""

import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dask.distributed")
# found, not imported: collection (in each xdist worker) does not pay their import (~1-3 s each)
pytestmark = pytest.mark.skipif(any(importlib.util.find_spec(m) is None for m in ("xarray", "zarr",)),
                                reason="needs xarray and zarr")

from lpvctrl.campaign.report import make_report, replay  # noqa: E402
from lpvctrl.campaign.runner import gather_interruptible, run_campaign  # noqa: E402
from lpvctrl.campaign.spec import load_spec, spec_from_dict  # noqa: E402
from lpvctrl.campaign.store import open_results  # noqa: E402
from lpvctrl.campaign.tasks import netsim_task, run_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "lpvctrl" / "examples" / "campaigns" / "campaign_smoke.toml"


def tiny(**over):
    d = {"format": "lpvctrl-campaign/1", "name": "tiny", "engine": "netsim", "plant": "vtol",
         "controller": "published", "gamma_certified": "none",
         "grid": {"disturbance": ["pulse", "step"]},
         "random": {"draws": 3, "seed": 5, "amplitude": {"uniform": [0.2, 1.0]}},
         "fixed": {"duration": 3.0, "initial": "zero", "width": 1.0}}
    d.update(over)
    return d


# ---------------------------------------------------------------------------- spec
@pytest.mark.parametrize("mutate, message", [
    (lambda d: d.update(grdi={}), r"unknown key 'grdi' \(did you mean 'grid'\?\)"),
    (lambda d: d["grid"].update(switch_perod=[1.0]), r"grid.switch_perod: unknown axis .*did you mean 'switch_period'"),
    (lambda d: d["grid"].update(disturbance=["pulze"]), r"grid.disturbance\[0\]: expected one of .*did you mean 'pulse'"),
    (lambda d: d["fixed"].update(duration="long"), r"fixed.duration: expected a finite number, given 'long'"),
    (lambda d: d["random"].update(amplitude={"gauss": [0, 1]}), r"random.amplitude: unknown draw 'gauss'"),
    (lambda d: d["random"].update(amplitude={"uniform": [1.0, 0.2]}), r"random.amplitude.uniform: expected \[low, high\]"),
    (lambda d: d["random"].update(draws=0), r"random.draws: expected a positive integer, given 0"),
    (lambda d: d.update(format="lpvctrl-campaign/9"), r"format: expected 'lpvctrl-campaign/1'"),
    (lambda d: d.update(engine="physics"), r"engine: unknown engine 'physics'"),
    (lambda d: d.update(engine="python:no_such_module_xyz:f"), r"cannot import module 'no_such_module_xyz'"),
    (lambda d: d["fixed"].update(disturbance="step"), r"fixed.disturbance: axis already given in \[grid\]"),
    (lambda d: d.update(gamma_certified="yes"), r"gamma_certified: expected one of"),
])
def test_bad_specs_name_the_field(mutate, message):
    d = tiny()
    mutate(d)
    with pytest.raises(ValueError, match=message):
        spec_from_dict(d)


def test_sweep_shape_order_and_draws_are_deterministic():
    s = spec_from_dict(tiny(grid={"switch_period": [0.5, 1.0, 2.0], "disturbance": ["pulse", "step"]}))
    assert s.dims == ("switch_period", "disturbance", "draw") and s.shape == (3, 2, 3) and s.size == 18
    sc = s.scenarios()
    # C order over the dims: the last grid axis and the draw vary fastest
    assert [c["switch_period"] for c in sc[:6]] == [0.5] * 6 and sc[6]["switch_period"] == 1.0
    assert [c["disturbance"] for c in sc[:6]] == ["pulse"] * 3 + ["step"] * 3
    # the same draw shares its random numbers across the grid; draws differ
    assert sc[0]["amplitude"] == sc[3]["amplitude"] == sc[17 - 2]["amplitude"]
    assert len({c["amplitude"] for c in sc[:3]}) == 3 and all(0.2 <= c["amplitude"] <= 1.0 for c in sc)
    assert len({c["seed"] for c in sc[:3]}) == 3
    # a re-parse of the stored text gives the same scenarios (grid order survives the round trip)
    again = spec_from_dict(json.loads(s.text()))
    assert again.scenarios() == sc and again.digest() == s.digest()
    assert spec_from_dict(tiny(random={"draws": 3, "seed": 6, "amplitude": {"uniform": [0.2, 1.0]}})).scenario(0) != sc[0]


def test_example_specs_load():
    s = load_spec(SMOKE)
    assert s.size <= 20
    v = load_spec(ROOT / "lpvctrl" / "examples" / "campaigns" / "campaign_vtol.toml")
    assert v.size == 10**4 and v.scenario(0)["duration"] == 60.0 and v.plant == "vtol"
    ph = load_spec(ROOT / "lpvctrl" / "examples" / "campaigns" / "campaign_unicycle_physics.toml")
    assert ph.size == 10**3 and ph.engine == "python:sim.campaign:physics_task" and ph.scenario(0)["agents"] == 5


def test_physics_engine_by_dotted_path():
    # lpvctrl resolves sim's task at run time; one MuJoCo scenario runs and reaches consensus
    s = load_spec(ROOT / "lpvctrl" / "examples" / "campaigns" / "campaign_unicycle_physics.toml")
    sc = dict(s.scenario(0), seconds=6.0)
    r = run_scenario(s.engine, {"plant": "unicycle", "controller": "published"}, 0, sc)
    assert r["status"] == 0, r["error"]
    m = r["metrics"]
    assert m["covered"] == 0.0 and m["consensus_final"] < 0.1 * m["consensus_initial"]
    assert r == {**r, "metrics": run_scenario(s.engine, {"plant": "unicycle", "controller": "published"}, 0,
                                              sc)["metrics"]}  # pure: the same numbers again


# ---------------------------------------------------------------------------- tasks
def test_netsim_task_is_the_simulator_and_pure():
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim.network import controller_for, run
    from lpvctrl.netsim.signals import pulse

    s = spec_from_dict(tiny())
    sc = s.scenario(1)
    ctx = {"plant": "vtol", "controller": "published"}
    m = netsim_task(sc, ctx)
    assert netsim_task(sc, ctx) == m  # pure: same numbers again
    p = load_plant("vtol")
    res = run(p, controller_for("published", p), duration=3.0, seed=sc["seed"], initial="zero",
              disturbance=pulse(sc["amplitude"], 0.0, 1.0))
    assert m["ratio"] == pytest.approx(res.z_l2 / res.w_l2, rel=1e-12)
    assert m["consensus_final"] == pytest.approx(np.abs(res.x[-1] - res.x[-1].mean(0)).max(), rel=1e-12)
    # a pulse of amplitude a on every agent and channel on [0, 1) s, trapezoid on the step grid
    # h = 0.05 (samples t = 0 .. 0.95 are on, the first counts half): ||w||^2 = a^2 N nw (1 - h/2)
    h = res.meta["step"]
    assert h == 0.05
    assert m["w_l2"] == pytest.approx(sc["amplitude"] * math.sqrt(4 * 5 * (1.0 - h / 2)), rel=1e-12)


def test_a_failing_scenario_is_recorded_not_raised():
    s = spec_from_dict(tiny(random={"draws": 1, "seed": 0, "channels": {"choice": ["9"]}}))
    r = run_scenario("netsim", {"plant": "vtol", "controller": "published"}, 0, s.scenario(0))
    assert r["status"] == 2 and "disturbance.channels" in r["error"] and r["metrics"] == {}


def test_trajectory_metrics_on_a_known_signal():
    from lpvctrl.campaign.tasks import trajectory_metrics

    t = np.linspace(0, 10, 1001)
    x = np.exp(-t)[:, None, None] * np.array([[1.0], [3.0]])[None]  # two agents, n = 1
    m = trajectory_metrics(t, x, None, 2.0, 4.0)
    assert m["ratio"] == 0.5 and m["peak_x"] == 3.0
    # max_i |x_i| = 3 e^-t drops below 2 % of 3 at t = ln 50
    assert m["settling_time"] == pytest.approx(math.log(50), abs=0.011)
    assert m["consensus_final"] == pytest.approx(np.exp(-10.0), rel=1e-9)


# ---------------------------------------------------------------------------- runner + store
def _same(a, b):
    for k in a.data_vars:
        if k != "seconds":
            np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=k)
    for k in a.coords:
        np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=k)


def test_campaign_runs_resumes_and_records_failures(tmp_path, client):
    spec = spec_from_dict(tiny(random={"draws": 3, "seed": 5, "amplitude": {"uniform": [0.2, 1.0]},
                                       "channels": {"choice": ["all", "9"]}}))
    out = tmp_path / "r.zarr"
    s1 = run_campaign(spec, out, client=client, progress=False, limit=2, batch=1)
    assert s1["submitted"] == 2 and s1["completed"] == 2
    ds = open_results(out)
    assert int(ds["done"].sum()) == 2
    s2 = run_campaign(spec, out, client=client, progress=False)
    assert s2["skipped"] == 2 and s2["submitted"] == spec.size - 2
    s3 = run_campaign(spec, out, client=client, progress=False)
    assert s3["submitted"] == 0
    ds = open_results(out)
    assert bool(ds["done"].all())
    # every stored number is the task's own, scenario by scenario
    for i, sc in enumerate(spec.scenarios()):
        pos = np.unravel_index(i, spec.shape)
        if sc["channels"] == "9":
            assert int(ds["status"].values[pos]) == 2 and "disturbance.channels" in ds.attrs["errors"][str(i)]
            assert math.isnan(float(ds["ratio"].values[pos]))
        else:
            m = netsim_task(sc, {"plant": "vtol", "controller": "published"})
            assert int(ds["status"].values[pos]) == 0
            assert float(ds["ratio"].values[pos]) == m["ratio"]
    assert (ds["status"] == 2).any() and (ds["status"] == 0).any()
    for k in ("spec", "controller_sha256", "lpvctrl_version", "git_commit"):
        assert ds.attrs[k]
    # a different spec refuses the same store
    other = spec_from_dict(tiny(name="other"))
    with pytest.raises(ValueError, match="holds a different campaign"):
        run_campaign(other, out, client=client, progress=False)
    with pytest.raises(ValueError, match="ending in .zarr"):
        run_campaign(spec, tmp_path / "r.nc", client=client, progress=False)

    # the report: histogram, worst list, replay byte-identical with the stored metrics
    paths = make_report(out, tmp_path / "rep", worst=3)
    names = {p.name for p in paths}
    assert {"ratio_hist.png", "summary.md", "summary.json"} <= names
    summ = json.loads((tmp_path / "rep" / "summary.json").read_text())
    ratios = [w["metrics"]["ratio"] for w in summ["worst"]]
    assert ratios == sorted(ratios, reverse=True) and ratios[0] == pytest.approx(float(np.nanmax(ds["ratio"].values)))
    i = summ["worst"][0]["index"]
    r1 = replay(out, i, tmp_path / "a.npz")
    r2 = replay(out, i, tmp_path / "b.npz")
    assert r1["match"] is True
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    from lpvctrl.netsim.network import load_run

    assert load_run(tmp_path / "a.npz").gain == r1["stored"]["ratio"] == r2["metrics"]["ratio"]


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))


def test_cli_bad_spec_exits_2_without_traceback(tmp_path, capsys):
    """`lpvctrl campaign` through its main() in process (an exception it did not turn into the
    one-line error would fail this test; the Ctrl-C test below starts the command as a process)."""
    from lpvctrl.app.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text(SMOKE.read_text().replace("[fixed]", "[fixed]\nduraton = 3.0"))
    assert main(["campaign", str(bad), "--out", str(tmp_path / "x.zarr")]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'duration'" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.zarr").exists()


def test_gather_interruptible_is_client_gather(client):
    # in the futures' order whatever order they finish in; a task's error raised as gather raises it
    futs = [client.submit(lambda k, s: (time.sleep(s), k)[1], k, 0.1 * (2 - k), pure=False) for k in range(3)]
    assert gather_interruptible(futs) == client.gather(futs) == [0, 1, 2]
    with pytest.raises(ZeroDivisionError):
        gather_interruptible([client.submit(lambda: 1 / 0, pure=False)])
    with pytest.raises(ValueError, match="distinct keys"):
        gather_interruptible([futs[0], futs[0]])


_RACE = """
import logging, os, signal, sys, threading, time
from dask.distributed import Client, LocalCluster
from lpvctrl.campaign.runner import gather_interruptible
errors = []
class H(logging.Handler):
    def emit(self, r):
        errors.append(r.getMessage())
logging.getLogger("tornado.application").addHandler(H())
cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=":0", silence_logs=40)
client = Client(cluster)
for how in ("client.gather", "gather_interruptible"):
    fut = client.submit(time.sleep, 3.0, pure=False)
    errors.clear()
    client.loop.add_callback(time.sleep, 1.5)  # the event loop busy when Ctrl-C comes (1.3 s of margin)
    threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT)).start()
    try:
        client.gather([fut]) if how == "client.gather" else gather_interruptible([fut])
        print(how, "not interrupted")
    except KeyboardInterrupt:
        time.sleep(2.0)  # the loop free again: what Ctrl-C left scheduled on it runs
        print(how, "interrupted, tornado errors:", len(errors))
    client.cancel([fut])
client.close()
cluster.close()
"""


def test_ctrl_c_while_the_event_loop_is_busy_leaves_no_traceback():
    # The race behind a Ctrl-C traceback seen once in CI: distributed's sync() (client.gather,
    # Future.result) answers KeyboardInterrupt by scheduling a cancel that fails when its
    # coroutine has not started. With the loop busy the window is certain, not a matter of luck.
    r = subprocess.run([sys.executable, "-c", _RACE], cwd=ROOT, env=_env(), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    # the setup does reach the window (if a distributed release fixes sync(), this line says so)
    assert "client.gather interrupted, tornado errors: 1" in r.stdout, r.stdout + r.stderr[-2000:]
    assert "gather_interruptible interrupted, tornado errors: 0" in r.stdout, r.stdout + r.stderr[-2000:]


@pytest.mark.integration
def test_ctrl_c_keeps_what_finished(tmp_path):
    # 240 scenarios (about 80 s of work on 2 cores): the signal comes after the first 2, long
    # before the end, and the process is checked to be still running when signalled
    d = tiny(gamma_certified="none", grid={"disturbance": ["pulse", "step", "sine", "chirp"]},
             random={"draws": 60, "seed": 1}, fixed={"duration": 30.0, "initial": "zero"})
    import tomllib  # noqa: F401  (the spec is written as TOML by hand below)

    spec_file = tmp_path / "c.toml"
    spec_file.write_text(
        'format = "lpvctrl-campaign/1"\nname = "ctrlc"\nplant = "vtol"\ngamma_certified = "none"\n'
        '[grid]\ndisturbance = ["pulse", "step", "sine", "chirp"]\n[random]\ndraws = 60\nseed = 1\n'
        '[fixed]\nduration = 30.0\ninitial = "zero"\n')
    out = tmp_path / "c.zarr"
    p = subprocess.Popen([sys.executable, "-m", "lpvctrl", "campaign", str(spec_file), "--out", str(out),
                          "--workers", "1", "--batch", "1", "--quiet"], cwd=ROOT, env=_env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        import zarr

        deadline = time.time() + 240
        n = 0
        while time.time() < deadline and p.poll() is None:
            time.sleep(0.5)
            if (out / "done").exists():
                n = int(np.asarray(zarr.open_group(str(out), mode="r", zarr_format=2)["done"][...]).sum())
                if n >= 2:
                    break
        assert n >= 2, "no results arrived in time"
        assert p.poll() is None, "the campaign finished before it could be interrupted"
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130 and "interrupted" in err and "Traceback" not in err
    ds = open_results(out)
    done = ds["done"].values.reshape(-1)
    assert 2 <= done.sum() < 240
    spec = spec_from_dict(d | {"name": "ctrlc"})
    assert spec.size == 240
    for i in np.flatnonzero(done)[:2]:  # what finished is kept and is the task's own result
        sc = load_spec(spec_file).scenario(int(i))
        assert float(ds["ratio"].values.reshape(-1)[i]) == netsim_task(sc, {"plant": "vtol", "controller": "published"})["ratio"]


def test_gamma_from_the_controller_says_what_its_certificate_covers(toy, synth_toy):
    """gamma_certified = "controller": the store's gamma_covers is the certificate's own coverage (an
    any-rate certificate covers a sampled exchange), not the first-round certificate's text."""
    import dataclasses

    from lpvctrl.campaign.runner import certified_gamma

    ctrl = synth_toy.controller
    g, cover = certified_gamma("controller", toy, ctrl)
    assert g == ctrl.info["certificate"]["gamma_certified"]
    assert "tau_dot = grad tau . rho_dot" in cover and "region: whole box" in cover
    info = dict(ctrl.info)
    info["certificate"] = dict(info["certificate"], coverage=dict(info["certificate"]["coverage"], delay_rate="any"))
    _, cover = certified_gamma("controller", toy, dataclasses.replace(ctrl, info=info))
    assert "any rate (sample-and-hold" in cover


def test_covered_follows_the_controllers_certificate(toy):
    """A scenario is covered (its ratio bounded by gamma) by the rule of the certificate its gamma
    comes from: the campaign's own (the plant's delay, a common rho), or the controller's recorded
    coverage (an any-rate certificate covers a sampled exchange within its tau_bar; a mismatch
    certificate a mismatch within its bound, with the controllers on its rho)."""
    from lpvctrl.campaign.tasks import covered

    base = {"initial": "zero", "delay": "plant", "rho_mismatch": "none", "controller_rho": "own", "tau": 0.01,
            "exchange_period": 0.005, "transport": 0.005, "packet_loss": 0.0, "max_losses": 0, "jitter": 0.0,
            "seed": 0}
    ex = dict(base, delay="exchange")  # tau_bar_eff = 0.005 + 0.005 = 0.01 <= the toy's tau_bar 0.03
    cov = {"region": "whole box", "tau_bar": 0.03, "delay_rate": "grad", "tau_dot_max": 0.02, "mismatch": [0.0],
           "controller_rho": "own"}
    assert covered(base) and not covered(dict(base, initial="random")) and not covered(ex)
    assert covered(base, cov, toy) and not covered(ex, cov, toy)
    anyrate = dict(cov, delay_rate="any")
    assert covered(ex, anyrate, toy) and covered(dict(base, delay="constant"), anyrate, toy)
    # tau_bar_eff = transport + jitter + (max_losses + 1) period: 0.005 + 0.02 = 0.025 inside, 0.005 + 0.03 not
    assert covered(dict(ex, exchange_period=0.02), anyrate, toy)
    assert not covered(dict(ex, exchange_period=0.03), anyrate, toy)
    assert not covered(dict(base, delay="constant"), cov, toy)  # grad with tau_dot_max > 0: the plant's tau only
    mis = dict(base, rho_mismatch=0.1)
    assert not covered(mis) and not covered(mis, cov, toy)
    assert covered(mis, dict(cov, mismatch=[0.2]), toy)
    assert not covered(mis, dict(cov, mismatch=[0.2], controller_rho="common"), toy)
    assert not covered(base, dict(cov, region="grid 5^1"), toy)


def test_netsim_task_judges_covered_by_the_controllers_certificate(toy, synth_toy, tmp_path):
    """With gamma_certified = "controller" the task's covered column reads the controller's recorded
    coverage: the same sampled-exchange scenario is covered under an any-rate record, not under
    the synthesis's grad one (the gains are the same; only the record differs here)."""
    import dataclasses

    from lpvctrl.campaign.tasks import NETSIM_AXES

    toy_file = str(Path(__file__).parent / "data" / "toy_scalar.toml")
    ctrl = synth_toy.controller.with_plant(toy)
    info = dict(ctrl.info)
    info["certificate"] = dict(info["certificate"], coverage=dict(info["certificate"]["coverage"], delay_rate="any"))
    files = {"grad": tmp_path / "grad.json", "any": tmp_path / "any.json"}
    ctrl.save(files["grad"])
    dataclasses.replace(ctrl, info=info).save(files["any"])
    sc = {k: a.default for k, a in NETSIM_AXES.items()}
    sc.update(duration=0.2, initial="zero", delay="exchange", exchange_period=0.005, transport=0.005, seed=0,
              agents="none")
    got = {k: netsim_task(sc, {"plant": toy_file, "controller": str(f), "gamma_source": "controller"})["covered"]
           for k, f in files.items()}
    assert got == {"grad": 0.0, "any": 1.0}
    # the campaign's own certificate (gamma_certified = "certify"): the plant's delay only
    assert netsim_task(sc, {"plant": toy_file, "controller": str(files["any"]), "gamma_source": "certify"})["covered"] == 0.0
