"""Benchmark: the VTOL network (published gains) for 60 s simulated, N = 4, 100, 1000, 10000.

Each N runs in its own subprocess so that its peak memory (max RSS) is its own. Prints a table
and writes bench/results/netsim.json: wall time, peak memory, simulated/wall ratio, steps, and
the cost per agent-step (linear cost in N means this stays flat); then the same run as a user
types it, ``lpvctrl simulate vtol --agents N --duration 60 --disturbance pulse --out F --quiet``,
timed as a whole process (imports, plant and controller checks, the file written).

    python bench/bench_netsim.py [--agents 4 100 1000 10000] [--duration 60]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path


def one(N: int, duration: float) -> dict:
    import numpy as np

    from lpvctrl import signals
    from lpvctrl.netsim import network as netsim
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.paper.published import published_controller

    plant, ctrl = load_plant("vtol"), published_controller("vtol")
    t_build = time.perf_counter()
    pats, eig, desc = netsim.network_patterns(plant, None if N == 4 else N)
    net = netsim.Network(plant, ctrl, pats, eig)
    h = netsim.default_step(net)
    build = time.perf_counter() - t_build
    sw = signals.paper_switching(net.m, 1.0, duration, rng=0)
    x0 = np.random.default_rng(0).uniform(-1, 1, size=(N, plant.n))
    rec = int(round(1.0 / h))  # keep one sample a second (norms still use every step)
    t = time.perf_counter()
    res = netsim.simulate(net, signals.paper_vtol(), sw, duration, step=h,
                          disturbance=signals.pulse(0.5, 0.0, 5.0), x0=x0, record_every=rec)
    wall = time.perf_counter() - t
    n_steps = res.meta["n_steps"]
    return {
        "N": N, "duration_s": duration, "step_s": h, "n_steps": n_steps, "patterns": desc,
        "build_s": build, "wall_s": wall, "sim_over_wall": duration / wall,
        "us_per_step": 1e6 * wall / n_steps, "ns_per_agent_step": 1e9 * wall / (n_steps * N),
        "peak_rss_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "final_max_abs_x": float(np.abs(res.x[-1]).max()),
    }


def whole_process(N: int, duration: float) -> dict:
    """The CLI run timed from the outside: wall seconds of the whole process."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "lpvctrl", "simulate", "vtol", "--agents", str(N), "--duration", str(duration),
               "--disturbance", "pulse", "--out", str(Path(d) / "run.npz"), "--quiet"]
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        wall = time.perf_counter() - t
    return {"cli_wall_s": wall, "cli_sim_over_wall": duration / wall, "cli": " ".join(["lpvctrl"] + cmd[3:-3])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[4, 100, 1000, 10000])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "netsim.json"))
    a = ap.parse_args(argv)
    if a.one is not None:
        print(json.dumps(one(a.one, a.duration)))
        return 0
    rows = []
    print(f"{'N':>6} {'step':>6} {'steps':>6} {'wall s':>8} {'sim/wall':>9} {'us/step':>8} "
          f"{'ns/agent-step':>13} {'peak MiB':>9} {'CLI wall s':>10} {'CLI sim/wall':>12}")
    for N in a.agents:
        out = subprocess.run([sys.executable, __file__, "--one", str(N), "--duration", str(a.duration)],
                             check=True, capture_output=True, text=True).stdout
        r = json.loads(out.strip().splitlines()[-1])
        r.update(whole_process(N, a.duration))
        rows.append(r)
        print(f"{r['N']:>6} {r['step_s']:>6} {r['n_steps']:>6} {r['wall_s']:>8.3f} {r['sim_over_wall']:>9.1f} "
              f"{r['us_per_step']:>8.1f} {r['ns_per_agent_step']:>13.1f} {r['peak_rss_MiB']:>9.1f} "
              f"{r['cli_wall_s']:>10.2f} {r['cli_sim_over_wall']:>12.1f}", flush=True)
    path = Path(a.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "plant": "vtol", "controller": "published (48)-(51)",
            "integrator": "RK4 + cubic Hermite history", "target": "N = 1000 >= 13x real time as a whole process (issue 17)",
            "note": "timed while another job held one of the two cores" if os.environ.get("BENCH_LOADED") else "quiet"}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"meta": meta, "runs": rows}, indent=1))
    os.replace(tmp, path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
