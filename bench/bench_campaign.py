"""Benchmark: campaigns on Dask on this machine, and a paper estimate for a 100-core cluster.

Measures, for campaign_vtol.toml (10^4 scenarios of the 4-agent VTOL network, 60 s each):
a measured fraction run with 1 worker and with 2 workers (scenarios per second, speed-up,
peak memory per worker), the result store size, the extrapolated wall time of the full
campaign, Dask's per-task overhead (no-op tasks through the same cluster), and the same for a
fraction of the 10^3-scenario physics campaign (5 MuJoCo unicycles). Then writes the campaign
report of the 2-worker run under renders/campaigns/ (with --report). Prints a table and writes
bench/results/campaign.json. The machine is shared: the load average is recorded beside each
figure, and the scenarios-per-second figures are only as good as the cores that were free.

    python bench/bench_campaign.py [--n1 100] [--n2 200] [--physics 40] [--full] [--report DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
EX = ROOT / "lpvctrl" / "examples" / "campaigns"


def _size(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def _load() -> float:
    return os.getloadavg()[0]


def _noop(i):
    return i


def overhead(workers: int, n: int = 2000) -> dict:
    """Per-task cost of Dask itself: n no-op tasks through a LocalCluster of ``workers``."""
    from lpvctrl.campaign.runner import dask_client

    client, cluster = dask_client(workers)
    try:
        client.gather(client.map(_noop, range(50), pure=False))  # warm up
        t = time.perf_counter()
        client.gather(client.map(_noop, range(n), pure=False))
        dt = time.perf_counter() - t
    finally:
        client.close()
        cluster.close()
    return {"tasks": n, "wall_s": dt, "per_task_ms": 1e3 * dt / n}


def campaign(spec_path: Path, workers: int, limit: int | None, out: Path) -> dict:
    import numpy as np

    from lpvctrl.campaign.runner import run_campaign
    from lpvctrl.campaign.spec import load_spec
    from lpvctrl.campaign.store import open_results

    spec = load_spec(spec_path)
    load0 = _load()
    t = time.perf_counter()
    s = run_campaign(spec, out, workers=workers, limit=limit, progress=True)
    total = time.perf_counter() - t
    ds = open_results(out)
    sec = ds["seconds"].values.reshape(-1)
    sec = sec[np.isfinite(sec)]
    return {"spec": spec_path.name, "scenarios_total": spec.size, "ran": s["completed"], "workers": workers,
            "campaign_wall_s": s["wall_s"], "wall_with_startup_s": total,
            "scenarios_per_s": s["scenarios_per_s"], "task_s_mean": float(sec.mean()) if sec.size else None,
            "worker_peak_rss_mb": s.get("worker_peak_rss_mb"), "status": s["status"],
            "store_bytes": _size(out), "load_avg_before": load0, "load_avg_after": _load(),
            "gamma_certified": s["gamma_certified"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n1", type=int, default=100, help="VTOL scenarios with 1 worker (default 100)")
    ap.add_argument("--n2", type=int, default=200, help="VTOL scenarios with 2 workers (default 200)")
    ap.add_argument("--physics", type=int, default=40, help="physics scenarios with 2 workers (default 40)")
    ap.add_argument("--full", action="store_true", help="run all 10^4 + 10^3 scenarios (hours on 2 cores)")
    ap.add_argument("--report", default=None, help="write the VTOL campaign report of the 2-worker run here")
    ap.add_argument("--keep", default=None, help="keep the 2-worker VTOL store at this path (.zarr)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "campaign.json"))
    a = ap.parse_args(argv)
    out = Path(a.out)
    if not out.parent.is_dir():
        print(f"bench_campaign: error: --out folder {out.parent} does not exist", file=sys.stderr)
        return 2
    if a.keep and (not a.keep.endswith(".zarr") or Path(a.keep).exists()):
        print(f"bench_campaign: error: --keep expected a new .zarr path, given {a.keep!r}", file=sys.stderr)
        return 2
    n1, n2, n3 = (None, None, None) if a.full else (a.n1, a.n2, a.physics)
    tmp = Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    res = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "load_avg_start": _load()},
           "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}
    try:
        v1 = campaign(EX / "campaign_vtol.toml", 1, n1, tmp / "v1.zarr")
        store2 = Path(a.keep) if a.keep else tmp / "v2.zarr"
        v2 = campaign(EX / "campaign_vtol.toml", 2, n2, store2)
        ov = overhead(2)
        ph = campaign(EX / "campaign_unicycle_physics.toml", 2, n3, tmp / "p2.zarr")
        if a.report:
            from lpvctrl.campaign.report import make_report

            make_report(store2, a.report, worst=10, replay_worst=3)
    except KeyboardInterrupt:
        print("bench_campaign: interrupted", file=sys.stderr)
        return 130
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    full_v = v2["scenarios_total"] / v2["scenarios_per_s"]
    full_p = ph["scenarios_total"] / ph["scenarios_per_s"]
    cores = 100

    def cluster(c_task: float, n: int) -> dict:
        # per-scenario cost spread over 100 single-thread workers, plus the scheduler's serial
        # per-task overhead (measured here: it does not shrink with cores), plus one cluster start
        compute = n * c_task / cores
        sched = n * ov["per_task_ms"] / 1e3
        return {"cores": cores, "compute_s": compute, "scheduler_s": sched, "startup_s": 10.0,
                "wall_s": max(compute, sched) + 10.0}

    res.update({
        "vtol_1_worker": v1, "vtol_2_workers": v2, "speedup_1_to_2": v2["scenarios_per_s"] / v1["scenarios_per_s"],
        "vtol_full_extrapolated_s": full_v, "physics_2_workers": ph, "physics_full_extrapolated_s": full_p,
        "dask_overhead": ov,
        "cluster_100_cores": {"vtol_1e4": cluster(v2["task_s_mean"], v2["scenarios_total"]),
                              "physics_1e3": cluster(ph["task_s_mean"], ph["scenarios_total"])},
        "fraction_note": ("measured fractions (--n1/--n2/--physics) of the full campaigns; full-campaign times "
                          "are extrapolated from the measured rate" if not a.full else "full campaigns"),
    })
    res["machine"]["load_avg_end"] = _load()
    from lpvctrl.atomic import write_json_atomic

    write_json_atomic(res, out)
    rows = [
        ("VTOL 1 worker", f"{v1['ran']} of {v1['scenarios_total']}: {v1['scenarios_per_s']:.3g} scen/s, "
                          f"task {v1['task_s_mean']:.3g} s, load {v1['load_avg_before']:.1f}"),
        ("VTOL 2 workers", f"{v2['ran']} of {v2['scenarios_total']}: {v2['scenarios_per_s']:.3g} scen/s, "
                           f"task {v2['task_s_mean']:.3g} s, load {v2['load_avg_before']:.1f}"),
        ("speed-up 1 -> 2", f"{res['speedup_1_to_2']:.2f}x"),
        ("peak RSS per worker", ", ".join(f"{v:.0f} MB" for v in (v2["worker_peak_rss_mb"] or {}).values())),
        ("store (10^4 allocated)", f"{v2['store_bytes'] / 1e6:.2f} MB"),
        ("VTOL 10^4 extrapolated", f"{full_v / 3600:.2f} h on 2 workers"),
        ("Dask overhead", f"{ov['per_task_ms']:.2f} ms per task"),
        ("physics 2 workers", f"{ph['ran']} of {ph['scenarios_total']}: {ph['scenarios_per_s']:.3g} scen/s, "
                              f"task {ph['task_s_mean']:.3g} s; 10^3 extrapolated {full_p / 3600:.2f} h"),
        ("100 cores (paper)", f"VTOL 10^4: {res['cluster_100_cores']['vtol_1e4']['wall_s']:.0f} s, "
                              f"physics 10^3: {res['cluster_100_cores']['physics_1e3']['wall_s']:.0f} s"),
    ]
    for k, v in rows:
        print(f"{k:24s} {v}")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
