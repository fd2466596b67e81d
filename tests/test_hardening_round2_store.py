"""Issue 22 items 5, 7 and 14: a campaign store that lost a chunk is recomputed on resume (not
"done" with NaN metrics) and refused by the report in one line; metadata damage is one line;
counts and workers are validated before the store is created; the largest scenario's memory is
estimated before anything runs."""

import importlib.util
import json
import math
import shutil

import numpy as np
import pytest

# found, not imported: collection (in each xdist worker) does not pay their import (~1-3 s each)
pytestmark = pytest.mark.skipif(any(importlib.util.find_spec(m) is None for m in ("xarray", "zarr",)),
                                reason="needs xarray and zarr")

from lpvctrl.app.cli import main  # noqa: E402
from lpvctrl.campaign.spec import spec_from_dict  # noqa: E402
from lpvctrl.campaign.store import ResultStore, chunk_damage, create_store, open_results  # noqa: E402
from lpvctrl.campaign.tasks import resolve_engine  # noqa: E402


def tiny(**over):
    d = {"format": "lpvctrl-campaign/1", "name": "tiny", "engine": "netsim", "plant": "vtol",
         "controller": "published", "gamma_certified": "none",
         "grid": {"disturbance": ["pulse", "step"]},
         "random": {"draws": 3, "seed": 5, "amplitude": {"uniform": [0.2, 1.0]}},
         "fixed": {"duration": 3.0, "initial": "zero", "width": 1.0}}
    d.update(over)
    return d


@pytest.fixture
def finished(tmp_path):
    """A store of the tiny spec with every scenario done (known metrics: ratio = index + 1),
    written through ResultStore as the runner writes it (no Dask)."""
    spec = spec_from_dict(tiny(), source=str(tmp_path / "tiny.toml"))
    (tmp_path / "tiny.toml").write_text("")  # the spec's source (the report's replay commands name it)
    eng = resolve_engine(spec.engine)
    out = tmp_path / "r.zarr"
    create_store(out, spec, eng.metrics, {"spec": json.dumps(spec.raw), "spec_digest": spec.digest(),
                                          "spec_source": spec.source, "engine": spec.engine, "plant": "vtol",
                                          "controller": "published", "gamma_certified": math.nan,
                                          "metrics": dict(eng.metrics)})
    store = ResultStore(out, spec, eng.metrics)
    for i in range(spec.size):
        store.add({"index": i, "status": 0, "error": "", "seconds": 0.1,
                   "metrics": {m: float(i + 1) for m in eng.metrics}})
    store.flush()
    return spec, eng, out


def test_every_chunk_is_written(finished):
    spec, eng, out = finished
    assert chunk_damage(out) == []
    for m in list(eng.metrics) + ["status", "seconds", "done"]:
        assert (out / m / "0.0").is_file(), m  # one chunk here: the shape is (2, 3)
    ds = open_results(out)
    np.testing.assert_array_equal(ds["ratio"].values.reshape(-1), np.arange(1, spec.size + 1))


def test_deleted_chunk_is_redone_on_resume(finished, capsys):
    spec, eng, out = finished
    (out / "ratio" / "0.0").unlink()
    assert chunk_damage(out) == [("ratio", (0, 0), "missing")]
    with pytest.raises(ValueError, match=r"is damaged: ratio/0\.0 missing; rerun the campaign"):
        open_results(out)
    store = ResultStore(out, spec, eng.metrics)  # what run_campaign opens on a resume
    assert store.lost[0] == spec.size and "ratio/0.0 missing" in store.lost[1]
    assert not store.done_mask().any()  # the lost scenarios are pending again, not "done" with NaN
    assert chunk_damage(out) == []


def test_truncated_chunk_is_redone_and_reported(finished, tmp_path, capsys):
    spec, eng, out = finished
    f = out / "seconds" / "0.0"
    f.write_bytes(f.read_bytes()[:10])
    (name, idx, why), = chunk_damage(out)
    assert (name, idx) == ("seconds", (0, 0)) and why.startswith("does not decode")
    assert main(["campaign-report", str(out), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "seconds/0.0 does not decode" in err and "Traceback" not in err
    assert not (tmp_path / "rep").exists()
    store = ResultStore(out, spec, eng.metrics)
    assert store.lost[0] == spec.size and not f.exists() and not store.done_mask().any()


def test_lost_done_chunk_means_rerun(finished):
    spec, eng, out = finished
    (out / "done" / "0.0").unlink()
    assert chunk_damage(out) == [("done", (0, 0), "missing")]
    store = ResultStore(out, spec, eng.metrics)
    assert store.lost[0] == spec.size and not store.done_mask().any()
    st = np.asarray(store.group["status"][...])
    assert (st == -1).all()


@pytest.mark.parametrize("damage,named", [
    (lambda out: (out / "done" / ".zarray").unlink(), r"done/\.zarray is missing"),
    (lambda out: (out / ".zattrs").write_text("{not json"), r"\.zattrs is not readable JSON"),
    (lambda out: (out / "ratio" / ".zarray").write_text("[]"), r"ratio/\.zarray is not a JSON table"),
])
def test_damaged_metadata_is_one_line(finished, tmp_path, capsys, damage, named):
    import re

    spec, eng, out = finished
    damage(out)
    assert main(["campaign-report", str(out), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(named, err) and "Traceback" not in err, err
    with pytest.raises(ValueError, match=named):
        ResultStore(out, spec, eng.metrics)


def test_old_store_without_all_chunks_written(finished):
    """A store written before every chunk was written: a missing chunk counts only where its
    scenarios are done."""
    spec, eng, out = finished
    attrs = json.loads((out / ".zattrs").read_text())
    del attrs["all_chunks_written"]
    (out / ".zattrs").write_text(json.dumps(attrs))
    (out / "done" / "0.0").unlink()  # nothing done then: a chunk never written is not damage
    assert chunk_damage(out) == []


# -- item 14: counts validated first ---------------------------------------------------------------
def test_report_counts_refused(finished, tmp_path, capsys):
    spec, eng, out = finished
    for flag in ("--worst", "--replay-worst"):
        assert main(["campaign-report", str(out), "--out", str(tmp_path / "rep"), flag, "-5"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{flag}: expected a non-negative count" in err
    assert not (tmp_path / "rep").exists()


@pytest.mark.parametrize("args,named", [
    (["--workers", "0"], r"--workers: expected a positive integer"),
    (["--workers", "-3"], r"--workers: expected a positive integer"),
    (["--limit", "-5"], r"--limit: expected a non-negative integer"),
])
def test_campaign_options_refused_before_the_store(tmp_path, capsys, args, named):
    import re

    spec = tmp_path / "q.toml"
    spec.write_text('format = "lpvctrl-campaign/1"\nname = "q"\nplant = "vtol"\ngamma_certified = "none"\n'
                    '[fixed]\nduration = 1.0\n')
    out = tmp_path / "q.zarr"
    assert main(["campaign", str(spec), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(named, err), err
    assert not out.exists()


# -- item 5: the memory of the largest scenario, before anything runs -------------------------------
def test_campaign_memory_estimate(tmp_path, capsys):
    from lpvctrl.campaign.runner import scenario_bytes
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.paper.published import published_controller

    spec = tmp_path / "q.toml"
    spec.write_text('format = "lpvctrl-campaign/1"\nname = "q"\nplant = "vtol"\ngamma_certified = "none"\n'
                    '[fixed]\nagents = 1000000\n')
    out = tmp_path / "q.zarr"
    assert main(["campaign", str(spec), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "1000000 agents" in err and "GB per worker, above the limit" in err, err
    assert not out.exists()
    # the estimate: T = duration / step / record_every + 1 samples of N agents x (2n + nu + ny + nz + nw)
    p = load_plant("vtol")
    s = spec_from_dict(tiny(fixed={"duration": 10.0, "step": 0.01, "record_every": 2, "agents": 8}))
    est, big = scenario_bytes(s, p, published_controller("vtol"))
    width = 2 * p.n + p.nu + p.ny + p.nz + p.nw
    assert big == {"agents": 8, "duration": 10.0, "step": 0.01, "record_every": 2}
    assert est == pytest.approx(2 * 8.0 * (10.0 / 0.01 / 2 + 1) * 8 * width)


@pytest.mark.integration
def test_resume_recomputes_a_deleted_chunk(tmp_path):
    """End to end on a one-worker Dask cluster: run, delete a metrics chunk, resume: every
    scenario is done again with the metrics it had, and the report works."""
    from dask.distributed import Client, LocalCluster

    from lpvctrl.campaign.report import make_report
    from lpvctrl.campaign.runner import run_campaign

    spec = spec_from_dict(tiny())
    out = tmp_path / "r.zarr"
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0", silence_logs=40)
    client = Client(cluster)
    try:
        run_campaign(spec, out, client=client, progress=False)
        before = open_results(out)["ratio"].values.copy()
        shutil.rmtree(out / "ratio")
        (out / "ratio").mkdir()
        with pytest.raises(ValueError):  # metadata gone: one line, not resumable
            run_campaign(spec, out, client=client, progress=False)
        shutil.rmtree(out)
        run_campaign(spec, out, client=client, progress=False)
        (out / "ratio" / "0.0").unlink()
        s = run_campaign(spec, out, client=client, progress=False)
        assert s["submitted"] == spec.size
        after = open_results(out)
        np.testing.assert_array_equal(after["ratio"].values, before)
        assert bool(after["done"].all())
        make_report(out, tmp_path / "rep", worst=2)
    finally:
        client.close()
        cluster.close()


def test_edited_store_attributes_refused(finished, tmp_path, capsys):
    """The store's record (spec, gamma_certified, what it covers) is hashed: an edit is refused."""
    spec, eng, out = finished
    import zarr

    g = zarr.open_group(str(out), mode="r", zarr_format=2)
    from lpvctrl.campaign.store import attrs_sha256

    assert g.attrs["attrs_sha256"] == attrs_sha256(g.attrs)  # as zarr read them back
    attrs = json.loads((out / ".zattrs").read_text())
    attrs["gamma_certified"] = 1e-3
    (out / ".zattrs").write_text(json.dumps(attrs))
    assert main(["campaign-report", str(out), "--out", str(tmp_path / "rep")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "were edited after it was written" in err


@pytest.mark.parametrize("args,named", [
    (["--duration", "1e300"], r"--duration: expected a positive number of seconds, at most 3600"),
    (["--budget", "10000000"], r"--budget: expected an integer in \[4, 1000000\]"),
    (["--workers", "0"], r"--workers: expected a positive integer"),
])
def test_falsify_sizes_refused_before_the_search(tmp_path, capsys, args, named):
    import re

    out = tmp_path / "f.json"
    assert main(["falsify", "vtol", "--out", str(out), "--gamma", "none", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(named, err), err
    assert not out.exists()


def test_physics_campaign_sizes_refused_at_spec_load():
    pytest.importorskip("mujoco")
    base = {"format": "lpvctrl-campaign/1", "name": "p", "engine": "python:sim.campaign:physics_task",
            "plant": "unicycle", "gamma_certified": "none"}
    spec_from_dict(dict(base, fixed={"agents": 5, "seconds": 2.0}))
    with pytest.raises(ValueError, match=r"agents: expected 2 to 1024 agents"):
        spec_from_dict(dict(base, fixed={"agents": 1000000}))
    with pytest.raises(ValueError, match=r"seconds: expected a duration in \(0, 3600\]"):
        spec_from_dict(dict(base, grid={"seconds": [1.0, 1e9]}))
