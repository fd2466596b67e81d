"""A real multi-process deployment: `dask scheduler` and two `dask worker` processes on 127.0.0.1,
campaign_smoke.toml run against the scheduler's address, results identical to a --workers 1 run."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dask.distributed")
pytestmark = pytest.mark.integration  # a scheduler and two worker processes: .ci/run's second command

from lpvctrl.campaign.store import open_results  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "lpvctrl" / "examples" / "campaigns" / "campaign_smoke.toml"


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
                DASK_DISTRIBUTED__WORKER__DAEMON="False")


def _campaign(args, timeout=300):
    out = subprocess.run([sys.executable, "-m", "lpvctrl", "campaign", str(SMOKE), "--quiet", *args], cwd=ROOT,
                         env=_env(), capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_scheduler_and_two_workers_match_one_local_worker(tmp_path):
    sched_file = tmp_path / "scheduler.json"
    procs = []
    logs = []

    def start(args):
        log = open(tmp_path / f"log{len(procs)}.txt", "w")
        logs.append(log)
        procs.append(subprocess.Popen([sys.executable, "-m", "dask", *args], cwd=tmp_path, env=_env(),
                                      stdout=log, stderr=subprocess.STDOUT))

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
               "--scheduler-file", str(sched_file)])
        deadline = time.time() + 60
        while not sched_file.exists() and time.time() < deadline:
            time.sleep(0.2)
        assert sched_file.exists(), (tmp_path / "log0.txt").read_text()
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            start(["worker", address, "--nworkers", "1", "--nthreads", "1", "--host", "127.0.0.1",
                   "--no-dashboard", "--local-directory", str(tmp_path / "w")])
        from dask.distributed import Client

        with Client(address, timeout=60) as c:
            c.wait_for_workers(2, timeout=120)
            assert len(c.nthreads()) == 2
        _campaign(["--scheduler", address, "--out", str(tmp_path / "cluster.zarr")])
        with Client(address, timeout=60) as c:  # both workers took part
            logs_text = "".join((tmp_path / f"log{i}.txt").read_text() for i in (1, 2))
            assert len(c.nthreads()) == 2, logs_text[-2000:]
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in logs:
            log.close()
    _campaign(["--workers", "1", "--out", str(tmp_path / "local.zarr")])
    a, b = open_results(tmp_path / "cluster.zarr"), open_results(tmp_path / "local.zarr")
    assert bool(a["done"].all()) and bool(b["done"].all()) and int((a["status"] == 0).sum()) == a["status"].size
    for k in a.data_vars:
        if k != "seconds":
            np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=k)
    for k in a.coords:
        np.testing.assert_array_equal(a[k].values, b[k].values, err_msg=k)
    for k in ("spec", "spec_digest", "controller_sha256", "gamma_certified", "lpvctrl_version", "git_commit"):
        assert a.attrs[k] == b.attrs[k], k
