"""Benchmark: cost of per-agent scheduling (MATH §9.3) and of a sampled exchange (MATH §9.1) in
the network simulator: the VTOL network (published gains), 60 s simulated, N = 4 (and larger N
on request), each variant the best of ``--repeat`` interleaved runs in this process:

* common:    one rho for every agent (the compiled common-rho map, the fast path);
* own:       random piecewise-constant offsets |delta| <= 0.01 redrawn every 1 s, controllers
             on their own rho_i (the per-agent staged map);
* common-controller: the same offsets, controllers on rho_bar;
* exchange:  common rho with a sampled exchange (h_s = 0.1 s, 20 % loss, <= 2 in a row, 0.02 s jitter).

Prints a table and writes bench/results/netsim_agents.json.

    python bench/bench_netsim_agents.py [--agents 4 100] [--duration 60] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path


def variants(N: int, duration: float, repeat: int) -> list[dict]:
    import numpy as np

    from lpvctrl import signals
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim import network as netsim
    from lpvctrl.paper.published import published_controller

    plant, ctrl = load_plant("vtol"), published_controller("vtol")
    pats, eig, _ = netsim.network_patterns(plant, None if N == 4 else N)
    net = netsim.Network(plant, ctrl, pats, eig)
    h = netsim.default_step(net)
    sw = signals.paper_switching(net.m, 1.0, duration, rng=0)
    x0 = np.random.default_rng(0).uniform(-1, 1, size=(N, plant.n))
    off = signals.random_offsets(N, [0.01], 1.0, duration, rng=1)
    ex = signals.SampledExchange(0.1, packet_loss=0.2, max_losses=2, jitter=0.02, seed=2, transport=None)
    cases = {"common": {}, "own": {"rho_offsets": off, "controller_rho": "own"},
             "common-controller": {"rho_offsets": off, "controller_rho": "common"}, "exchange": {"delay": ex}}
    best = {k: [float("inf"), float("inf"), None] for k in cases}
    for _ in range(repeat):  # interleaved, so that load from other jobs falls on every variant alike
        for name, kw in cases.items():
            t, c = time.perf_counter(), time.process_time()
            res = netsim.simulate(net, signals.paper_vtol(), sw, duration, step=h, x0=x0,
                                  disturbance=signals.pulse(0.5, 0.0, 5.0), record_every=int(round(1 / h)), **kw)
            b = best[name]
            b[0], b[1], b[2] = min(b[0], time.perf_counter() - t), min(b[1], time.process_time() - c), res
    rows = []
    for name, (wall, cpu, res) in best.items():
        rows.append({"N": N, "variant": name, "duration_s": duration, "step_s": h, "n_steps": res.meta["n_steps"],
                     "wall_s": wall, "cpu_s": cpu, "us_per_step": 1e6 * wall / res.meta["n_steps"],
                     "gain": res.gain, "tau_max": res.meta["tau_max"], "tau_bound": res.meta["tau_bound"]})
    base = rows[0]["wall_s"]
    for r in rows:
        r["vs_common"] = r["wall_s"] / base
        r["cpu_vs_common"] = r["cpu_s"] / rows[0]["cpu_s"]
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[4])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "netsim_agents.json"))
    a = ap.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from anywhere: the repo's lpvctrl
    from lpvctrl import write_json_atomic

    rows = []
    print(f"{'N':>6} {'variant':>18} {'steps':>6} {'wall s':>8} {'us/step':>8} {'x common':>9} {'cpu x':>6} {'gain':>8}")
    for N in a.agents:
        for r in variants(N, a.duration, a.repeat):
            rows.append(r)
            print(f"{r['N']:>6} {r['variant']:>18} {r['n_steps']:>6} {r['wall_s']:>8.3f} {r['us_per_step']:>8.1f} "
                  f"{r['vs_common']:>9.2f} {r['cpu_vs_common']:>6.2f} {r['gain']:>8.4f}", flush=True)
    meta = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "plant": "vtol", "controller": "published (48)-(51)",
            "note": "best of repeat; shared machine (other jobs running)"}
    write_json_atomic({"meta": meta, "runs": rows}, a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
