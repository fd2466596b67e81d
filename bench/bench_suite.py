"""The two README commands timed as whole processes, beside a fixed reference workload.

    python bench/bench_suite.py [--only tests|main|reference] [--repo PATH] [--keep]

- ``tests``: the README's test command without its install step (``python -m pytest -n 2 --dist loadfile``;
  the default options deselect ``slow`` and ``integration``), and then ``.ci/run``'s second
  command, ``python -m pytest -m integration``; each with an empty session cache.
- ``main``: the main job without its install step, ``python -m sim.demo``, writing into a fresh
  temporary folder (``--out``), so that its synthesis cache starts empty as on a clean clone.
- ``reference``: a fixed workload that does not change with the project, so that the two figures can
  be compared across machines: the VTOL synthesis LMIs (the paper's example, vertex mode) built
  with the project's LMI builder and solved once by cvxpy + Clarabel, in a fresh process.

Prints the figures and writes ``bench/results/suite.json`` (the targets: tests <= 180 s, main job
<= 120 s on the project's 2-core machine; the ratios to the reference carry to other machines).
The load average at the start is recorded: timings on a loaded machine are not comparable.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "suite.json"

REFERENCE = r"""
import time
t0 = time.perf_counter()
import cvxpy as cp
import lpvctrl
from lpvctrl.lmi.synthesis import build_synthesis
p = lpvctrl.load_plant("vtol")
t1 = time.perf_counter()
sp = build_synthesis(p, mode="vertex")
t2 = time.perf_counter()
sp.problem.solve(solver="CLARABEL")
t3 = time.perf_counter()
print(f"import {t1 - t0:.3f} build {t2 - t1:.3f} solve {t3 - t2:.3f} status {sp.problem.status}")
"""


def _run(cmd: list[str], cwd: Path, env: dict, log: Path) -> dict:
    t = time.perf_counter()
    with open(log, "w") as fh:
        proc = subprocess.run(cmd, cwd=cwd, env=env, stdout=fh, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t
    tail = log.read_text(errors="replace").splitlines()[-3:]
    return {"command": " ".join(cmd), "wall_s": round(wall, 2), "exit": proc.returncode, "tail": tail}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("tests", "main", "reference"), action="append",
                    help="run only these parts (repeatable; default all)")
    ap.add_argument("--repo", default=str(ROOT), help="the checkout to time (default this one)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folders (logs, the main job's output)")
    args = ap.parse_args(argv)
    parts = args.only or ["reference", "tests", "main"]
    repo = Path(args.repo).resolve()
    py = sys.executable
    work = Path(tempfile.mkdtemp(prefix="bench-suite-"))
    env = {k: v for k, v in os.environ.items() if k not in ("LPVCTRL_CACHE_DIR", "LPVCTRL_WITNESS")}
    env.update(MUJOCO_GL="egl", PYTHONPATH=str(repo))
    res: dict = {"date": time.strftime("%Y-%m-%d %H:%M"), "cores": os.cpu_count(),
                 "load_at_start": os.getloadavg()[0], "repo": str(repo)}
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo, capture_output=True, text=True)
        res["commit"] = commit.stdout.strip()
    except OSError:
        pass
    if "reference" in parts:
        r = _run([py, "-c", REFERENCE], repo, env, work / "reference.log")
        res["reference"] = r
        print(f"reference (VTOL synthesis LMIs, cvxpy + Clarabel): {r['wall_s']:.1f} s  {r['tail'][-1:]}")
    if "tests" in parts:
        r = _run([py, "-m", "pytest", "-n", "2", "--dist", "loadfile", "-q", "-p", "no:cacheprovider"], repo, env,
                 work / "tests.log")
        res["tests"] = r
        print(f"tests (README command, install excluded): {r['wall_s']:.1f} s, exit {r['exit']}: {r['tail'][-1:]}")
        r = _run([py, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "integration"], repo, env,
                 work / "integration.log")
        res["integration"] = r
        print(f"integration tests (.ci/run's second command): {r['wall_s']:.1f} s, exit {r['exit']}: {r['tail'][-1:]}")
    if "main" in parts:
        r = _run([py, "-m", "sim.demo", "--out", str(work / "renders")], repo, env, work / "main.log")
        res["main_job"] = r
        times = work / "renders" / "demo_times.json"
        if times.exists():
            res["main_job"]["stages_s"] = json.loads(times.read_text()).get("stages_s")
        print(f"main job (python -m sim.demo, empty cache): {r['wall_s']:.1f} s, exit {r['exit']}; "
              f"stages {res['main_job'].get('stages_s')}")
    old = json.loads(OUT.read_text()) if OUT.exists() else {}
    old.update({k: v for k, v in res.items()})
    # the ratios from the figures the file now holds (an --only run keeps the others' last figures)
    ref = old.get("reference", {}).get("wall_s")
    if ref:
        old["ratios_to_reference"] = {k: round(old[k]["wall_s"] / ref, 2)
                                      for k in ("tests", "integration", "main_job") if k in old}
        print(f"ratios to the reference: {old['ratios_to_reference']}")
    from lpvctrl.atomic import write_json_atomic

    write_json_atomic(old, OUT)
    print(f"wrote {OUT}" + (f"; logs in {work}" if args.keep else ""))
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
