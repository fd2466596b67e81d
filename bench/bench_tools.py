"""The analysis tools at interactive speed: delay margins and the falsifier, timed as whole processes.

    python bench/bench_tools.py [--only margin|falsify] [--falsify-limit 900]

- ``margin``: ``lpvctrl delay-margin`` on Gu et al.'s two-state system (A = diag(-2, -0.9),
  Ad = [[-1, 0], [-1, -1]]) with each functional, default options, a fresh cache each time (target
  <= 5 s; the answers are Jensen's 4.47 and Wirtinger's 6.059, the true margin 6.1725).
- ``falsify``: ``lpvctrl falsify vtol --controller F`` with its default budget and patience on the
  project's own synthesised VTOL controller (F from the synthesis cache, made first and not timed),
  two local workers (target <= 2 minutes and >= 0.95 of the frozen H-inf peak). A run still going
  after ``--falsify-limit`` seconds is stopped and recorded as such.

Prints the figures and writes ``bench/results/tools.json``; the load average at the start is
recorded (timings on a loaded machine are not comparable).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "results" / "tools.json"
A, AD = "[[-2, 0], [0, -0.9]]", "[[-1, 0], [-1, -1]]"


def _timed(cmd: list[str], env: dict, limit: float | None = None) -> dict:
    t = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=limit)
        out = {"exit": p.returncode, "stdout_tail": p.stdout.strip().splitlines()[-4:],
               "stderr_tail": p.stderr.strip().splitlines()[-2:]}
    except subprocess.TimeoutExpired:
        out = {"exit": None, "timed_out_after_s": limit}
    out["wall_s"] = round(time.perf_counter() - t, 2)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("margin", "falsify"), action="append")
    ap.add_argument("--falsify-limit", type=float, default=900.0, help="stop the falsifier after this many seconds")
    args = ap.parse_args(argv)
    parts = args.only or ["margin", "falsify"]
    lp = [sys.executable, "-m", "lpvctrl"]
    res: dict = {"date": time.strftime("%Y-%m-%d %H:%M"), "cores": os.cpu_count(), "load_at_start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory(prefix="bench-tools-") as tmp:
        env = dict(os.environ, LPVCTRL_CACHE_DIR=str(Path(tmp) / "cache"), PYTHONPATH=str(ROOT))
        if "margin" in parts:
            res["delay_margin"] = {}
            for fn in ("jensen", "wirtinger"):
                env_k = dict(env, LPVCTRL_CACHE_DIR=str(Path(tmp) / f"cache-{fn}"))  # nothing solved before
                r = _timed(lp + ["delay-margin", "--A", A, "--Ad", AD, "--functional", fn], env_k)
                res["delay_margin"][fn] = r
                print(f"delay-margin ({fn}): {r['wall_s']:.1f} s, {r.get('stdout_tail', [''])[-1:]}")
        if "falsify" in parts:
            sys.path.insert(0, str(ROOT))
            os.environ["LPVCTRL_CACHE_DIR"] = env["LPVCTRL_CACHE_DIR"]
            import lpvctrl

            ctrl, _, _ = lpvctrl.cached_synthesis("vtol", env["LPVCTRL_CACHE_DIR"], mode="vertex")
            f = Path(tmp) / "vtol.json"
            ctrl.save(f)
            out = Path(tmp) / "falsify.json"
            r = _timed(lp + ["falsify", "vtol", "--controller", str(f), "--workers", "2", "--out", str(out),
                             "--quiet"], env, limit=args.falsify_limit)
            if out.exists():
                d = json.loads(out.read_text())
                r.update({k: d.get(k) for k in ("simulations", "stopped", "duration", "gamma_found",
                                                "found_over_frozen", "gamma_certified", "budget", "patience")})
                r["frozen_peak"] = (d.get("frozen_peak") or {}).get("peak")
            res["falsify_vtol"] = r
            print(f"falsify vtol (own controller, default budget): {r['wall_s']:.1f} s, "
                  f"found/frozen {r.get('found_over_frozen')}, {r.get('simulations')} simulations, "
                  f"stopped: {r.get('stopped')}")
    old = json.loads(OUT.read_text()) if OUT.exists() else {}
    old.update(res)
    from lpvctrl.atomic import write_json_atomic

    write_json_atomic(old, OUT)
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
