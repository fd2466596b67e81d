"""Synthesis benchmarks: prints its figures and writes them to bench/results/synthesis.json.

    python bench/bench_synthesis.py [--quick] [--skip-grid] [--skip-central] [--central-limit 600]

1. Both examples, vertex mode, synthesis + certificate, per solver: wall time, peak memory
   (resident, this process), gamma*, claimed and certified gamma, largest gain.
   Target (VTOL, default solver): 5 s wall and < 1 GB.
2. The paper's 50-point grid for VTOL (target < 5 min, < 4 GB).
3. Synthesis against N: the LMIs do not depend on N; only the eigen-decomposition of the
   pattern family (here the sigma = 1, 2, 3 circulants) grows. N = 4, 100, 1000, 10000: dense
   eigenvalues of each matrix (what the design needs: the range), the full validated family
   (commutators, common U) up to N = 1000, and the closed form (45) as the check.
4. The same performance problem posed centrally on the whole N-agent VTOL network (one LMI set
   per topology, a full-order centralised controller of order N n), for N = 2, 3, ... until one
   solve takes longer than --central-limit seconds: the curve that shows why decomposition matters.
5. Issue 10 speed (``--only fast``), side by side in one run, median of ``--repeats`` runs, each
   the user's path ``synthesize(certificate=...)`` (``lpvctrl synth --certificate``):
   - claim, without the conditioning pass (one SDPA solve): the synthesis LMI re-checked at the
     vertices and the LKF transfer, solver-free, prove gamma* on the whole box; batched frozen
     spectra and peaks;
   - fast, without and with the conditioning pass: the same plus the reduced analysis LMI at the
     vertices with multi-convexity (SDPA) for the tight whole-box gamma;
   against the synthesis-only Clarabel path through cvxpy and the default pipeline (synthesis +
   the project's full certificate); VTOL grid mode (50 points) with the fast certificate, with
   and without conditioning. Targets: VTOL <= 3 s and < 1 GB, unicycle <= 3 s, VTOL grid <= 5 min
   and <= 4 GB. "median s" is in-process wall (synthesis + certificate), "process s" the whole
   subprocess (imports included; the SDPA synthesis no longer imports cvxpy, which alone takes about 1.2 s). ``--profile`` adds a cProfile
   of the VTOL fast case (top functions by cumulative time).
Each case runs in a fresh subprocess so that peak memory is its own.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: these figures time the solvers: no analysis is answered by a stored witness (lpvctrl/lmi/witness.py),
#: here or in the subprocesses
os.environ["LPVCTRL_WITNESS"] = "0"
OUT = ROOT / "bench" / "results" / "synthesis.json"


def _peak_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def case_vertex(plant: str, solver: str, mode: str = "vertex", grid: int | None = None) -> dict:
    import lpvctrl
    from lpvctrl.synth import synthesize

    p = lpvctrl.load_plant(plant)
    cpu, t = time.process_time(), time.perf_counter()
    res = synthesize(p, mode=mode, grid=grid, solver=solver)
    wall = time.perf_counter() - t
    c = res.certificate
    return {"plant": plant, "solver": solver, "mode": mode, "grid": grid, "wall_s": wall, "peak_mb": _peak_mb(),
            "cpu_s": time.process_time() - cpu, "loadavg": os.getloadavg()[0],
            "times": res.times, "gamma_star": res.gamma_star, "gamma_claimed": res.controller.gamma,
            "gamma_certified": c.gamma_certified, "certificate": c.passed,
            "max_gain": res.conditioning.get("max_gain"), "cond_I_minus_XY": res.conditioning.get("cond_I_minus_XY"),
            "status": {k: r.status for k, r in res.reports.items()}}


def case_fast(plant: str, solver: str, mode: str = "vertex", grid: int | None = None, certificate: str = "fast",
              condition: bool = True) -> dict:
    """synthesize(certificate="fast" | "claim"), the user's path (``lpvctrl synth --certificate``)."""
    import lpvctrl
    from lpvctrl.synth import synthesize

    p = lpvctrl.load_plant(plant)
    cpu, t = time.process_time(), time.perf_counter()
    res = synthesize(p, mode=mode, grid=grid, solver=solver, certificate=certificate, condition=condition)
    wall = time.perf_counter() - t
    c = res.certificate
    return {"plant": plant, "solver": solver, "mode": mode, "grid": grid, "certificate_kind": certificate,
            "condition": condition, "wall_s": wall, "synthesis_s": wall - res.times["certify"],
            "cpu_s": time.process_time() - cpu, "loadavg": os.getloadavg()[0],
            "certificate_s": c.seconds, "peak_mb": _peak_mb(), "times": res.times, "gamma_star": res.gamma_star,
            "gamma_claimed": res.controller.info["gamma_claimed"], "gamma_certified": c.gamma_certified,
            "certificate": c.passed, "max_gain": res.conditioning.get("max_gain"),
            "checks": {k.name: {"passed": k.passed, "detail": k.detail} for k in c.checks}}


def case_synth_only(plant: str, solver: str) -> dict:
    import lpvctrl
    from lpvctrl.synth import synthesize

    p = lpvctrl.load_plant(plant)
    cpu, t = time.process_time(), time.perf_counter()
    res = synthesize(p, solver=solver, certify_result=False)
    return {"plant": plant, "solver": solver, "wall_s": time.perf_counter() - t, "peak_mb": _peak_mb(),
            "cpu_s": time.process_time() - cpu, "loadavg": os.getloadavg()[0],
            "times": res.times, "gamma_star": res.gamma_star, "gamma_claimed": res.controller.gamma}


def case_profile(plant: str, solver: str) -> dict:
    import cProfile
    import io
    import pstats

    pr = cProfile.Profile(time.process_time)  # CPU time: the machine may be shared
    pr.enable()
    r = case_fast(plant, solver)
    pr.disable()
    buf = io.StringIO()
    pstats.Stats(pr, stream=buf).sort_stats("cumulative").print_stats(30)
    return {"plant": plant, "wall_s": r["wall_s"], "times": r["times"], "certificate_s": r["certificate_s"],
            "profile": buf.getvalue().splitlines()[-45:]}


def case_scaling(N: int) -> dict:
    import numpy as np

    import lpvctrl
    from lpvctrl.model.patterns import PatternFamily, circulant
    from lpvctrl.synth import synthesize

    sigmas = [s for s in (1, 2, 3) if s <= (N - 1) // 2] or [1]
    mats = [circulant(N, s) for s in sigmas]
    t = time.perf_counter()
    lam = [np.linalg.eigvalsh(P) for P in mats]  # the eigenvalue range: what the design needs
    t_eig = time.perf_counter() - t
    t_family = None
    if N <= 1000:  # the full validated family: commutators and one common orthogonal U (O(N^3) with a large constant)
        t = time.perf_counter()
        PatternFamily(np.stack(mats))
        t_family = time.perf_counter() - t
    k = np.arange(N)
    closed = [1 - np.cos(2 * np.pi * np.outer(k, np.arange(1, s + 1)) / N).sum(axis=1) / s for s in sigmas]
    p = lpvctrl.load_plant("vtol")
    t = time.perf_counter()
    res = synthesize(p, certify_result=False)  # the LMIs are the same for every N: lam in [0, 2]
    t_syn = time.perf_counter() - t
    return {"N": N, "eig_s": t_eig, "family_s": t_family, "synthesis_s": t_syn,
            "lam_range": [float(min(l.min() for l in lam)), float(max(l.max() for l in lam))],
            "closed_form_range": [float(min(c.min() for c in closed)), float(max(c.max() for c in closed))],
            "gamma_star": res.gamma_star, "peak_mb": _peak_mb()}


def case_central(N: int, solver: str) -> dict:
    """Centralised H-inf synthesis on the N-agent VTOL network: no modal decomposition."""
    import numpy as np

    import lpvctrl
    from lpvctrl.synth.central import centralised_gamma

    base = lpvctrl.load_plant("vtol")
    # N = 4: the paper's three 4-cycles; otherwise the ring (45) with sigma = 1 (for N = 2 the one
    # edge, normalised: [[1, -1], [-1, 1]])
    pats = base.patterns.matrices if N == 4 else (
        np.array([[[1.0, -1.0], [-1.0, 1.0]]]) if N == 2 else
        np.eye(N)[None] - 0.5 * (np.roll(np.eye(N), 1, 0) + np.roll(np.eye(N), -1, 0))[None])
    t = time.perf_counter()
    gamma, rep, nvar = centralised_gamma(base, pats, solver=solver)
    return {"N": N, "topologies": len(pats), "variables": nvar, "build_s": time.perf_counter() - t - rep.solve_time,
            "solve_s": rep.solve_time, "gamma": gamma, "status": rep.status, "peak_mb": _peak_mb()}


def _run(kind: str, *args, timeout: float | None = None) -> dict:
    cmd = [sys.executable, __file__, "--case", kind, *map(str, args)]
    t = time.perf_counter()
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=os.environ | {"PYTHONUNBUFFERED": "1"})
    except subprocess.TimeoutExpired:
        return {"case": kind, "args": list(args), "error": f"timed out after {timeout} s"}
    if out.returncode != 0:
        lines = out.stderr.strip().splitlines()
        why = [ln.strip() for ln in lines if "FAIL" in ln or "Error" in ln] or lines[-1:]
        return {"case": kind, "args": list(args), "error": why}
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["process_wall_s"] = time.perf_counter() - t
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", nargs="+", help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="default solver only, N up to 1000, central up to N = 3")
    ap.add_argument("--skip-grid", action="store_true")
    ap.add_argument("--skip-central", action="store_true")
    ap.add_argument("--central-limit", type=float, default=600.0)
    ap.add_argument("--repeats", type=int, default=3, help="runs per fast case (median reported; default 3)")
    ap.add_argument("--profile", action="store_true", help="with the fast part: cProfile the VTOL fast case")
    ap.add_argument("--only", nargs="+", choices=("vertex", "grid", "scaling", "central", "fast"), default=None,
                    help="run only these parts and merge them into the existing results file")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args()
    if a.case:
        kind, *args = a.case
        fn = {"vertex": lambda p, s: case_vertex(p, s), "grid": lambda p, s: case_vertex(p, s, "grid", 50),
              "scaling": lambda N: case_scaling(int(N)), "central": lambda N, s: case_central(int(N), s),
              "fast": lambda p, s: case_fast(p, s), "fast_grid": lambda p, s: case_fast(p, s, "grid", 50),
              "fast_nc": lambda p, s: case_fast(p, s, condition=False),
              "claim_nc": lambda p, s: case_fast(p, s, certificate="claim", condition=False),
              "fast_grid_nc": lambda p, s: case_fast(p, s, "grid", 50, condition=False),
              "synth_only": lambda p, s: case_synth_only(p, s), "profile": lambda p, s: case_profile(p, s)}[kind]
        print(json.dumps(fn(*args)))
        return
    from lpvctrl.lmi.solvers import DEFAULT_SOLVER, available_solvers

    out = Path(a.out)
    parts = set(a.only or ("vertex", "grid", "scaling", "central", "fast"))
    if a.skip_grid:
        parts.discard("grid")
    if a.skip_central:
        parts.discard("central")
    results: dict = json.loads(out.read_text()) if a.only and out.is_file() else {}
    results.update({"machine": f"{os.cpu_count()} cores", "date": time.strftime("%Y-%m-%d %H:%M")})
    solvers = [DEFAULT_SOLVER] if a.quick else [s for s in ("SDPA", "CLARABEL", "SCS") if s in available_solvers()]
    if "vertex" in parts:
        _vertex(results, solvers)
    if "fast" in parts:
        _fast(results, a.repeats, a.profile, grid="grid" in parts or not a.only)
    if "grid" in parts:
        r = _run("grid", "vtol", DEFAULT_SOLVER, timeout=1800)
        results["grid_vtol_50"] = r
        print("VTOL 50-point grid:", {k: r.get(k) for k in ("wall_s", "times", "peak_mb", "gamma_star", "gamma_certified", "certificate", "error")}, flush=True)
    if "scaling" in parts:
        results["scaling"] = []
        for N in ((4, 100, 1000) if a.quick else (4, 100, 1000, 10000)):
            r = _run("scaling", N, timeout=3600)
            results["scaling"].append(r)
            print("N =", N, {k: r.get(k) for k in ("eig_s", "family_s", "synthesis_s", "lam_range", "peak_mb", "error")}, flush=True)
    if "central" in parts:
        results["central"] = []
        for N in range(2, 4 if a.quick else 12):
            r = _run("central", N, DEFAULT_SOLVER, timeout=a.central_limit)
            results["central"].append(r)
            print("central N =", N, {k: r.get(k) for k in ("variables", "build_s", "solve_s", "gamma", "status", "peak_mb", "error")}, flush=True)
            if "error" in r or r.get("solve_s", 0) > a.central_limit:
                break
    import lpvctrl

    lpvctrl.write_json_atomic(results, out)
    print(f"wrote {out}")


def _median_run(kind, plant, solver, repeats, timeout=900):
    import statistics

    runs = [_run(kind, plant, solver, timeout=timeout) for _ in range(repeats)]
    ok = [r for r in runs if "error" not in r]
    if not ok:
        return runs[0]
    med = dict(sorted(ok, key=lambda r: r["wall_s"])[len(ok) // 2])
    med["runs_wall_s"] = [r["wall_s"] for r in ok]
    med["runs_process_s"] = [r["process_wall_s"] for r in ok]
    med["median_wall_s"] = statistics.median(med["runs_wall_s"])
    med["median_process_s"] = statistics.median(med["runs_process_s"])
    med["runs_cpu_s"] = [r.get("cpu_s") for r in ok]
    med["median_cpu_s"] = statistics.median([r.get("cpu_s", 0.0) for r in ok])
    return med


def _fast(results: dict, repeats: int, profile: bool, grid: bool) -> None:
    from lpvctrl.lmi.solvers import DEFAULT_SOLVER

    rows = []
    print(f"{'case':42s} {'median s':>8s} {'process s':>9s} {'cpu s':>6s} {'load':>5s} {'peak MB':>8s} {'gamma*':>8s} {'claimed':>8s} "
          f"{'certified':>9s} {'cert':>5s}")
    cases = [("claim_nc", p, DEFAULT_SOLVER, repeats, f"{p}: --no-condition --certificate claim") for p in ("unicycle", "vtol")]
    cases += [("fast_nc", p, DEFAULT_SOLVER, repeats, f"{p}: --no-condition --certificate fast") for p in ("unicycle", "vtol")]
    cases += [("fast", p, DEFAULT_SOLVER, repeats, f"{p}: --certificate fast (conditioned)") for p in ("unicycle", "vtol")]
    cases += [("synth_only", p, "CLARABEL", repeats, f"{p}: synthesis only, Clarabel via cvxpy") for p in ("unicycle", "vtol")]
    cases += [("vertex", "vtol", DEFAULT_SOLVER, 1, "vtol: synthesis + project certificate")]
    if grid:
        cases.append(("fast_grid", "vtol", DEFAULT_SOLVER, 1, "vtol grid 50: --certificate fast"))
        cases.append(("fast_grid_nc", "vtol", DEFAULT_SOLVER, 1, "vtol grid 50: --no-condition --cert. fast"))
    for kind, plant, solver, rep, label in cases:
        r = _median_run(kind, plant, solver, rep, timeout=1800)
        r["label"] = label
        rows.append(r)
        if "error" in r:
            print(f"{label:42s} error: {r['error']}", flush=True)
            continue
        g = lambda k: f"{r[k]:8.4f}" if r.get(k) is not None else f"{'-':>8s}"  # noqa: E731
        print(f"{label:42s} {r.get('median_wall_s', r['wall_s']):8.1f} {r.get('median_process_s', r['process_wall_s']):9.1f} "
              f"{r.get('median_cpu_s', r.get('cpu_s', 0.0)):6.1f} {r.get('loadavg', 0.0):5.1f} "
              f"{r['peak_mb']:8.0f} {g('gamma_star')} {g('gamma_claimed')} {g('gamma_certified'):>9s} "
              f"{str(r.get('certificate', '-')):>5s}", flush=True)
    # the grid rows under their own key, so that a later --only fast run keeps them
    results["fast"] = [r for r in rows if r.get("mode") != "grid"]
    if grid:
        results["fast_grid"] = [r for r in rows if r.get("mode") == "grid"]
    if profile:
        r = _run("profile", "vtol", DEFAULT_SOLVER, timeout=900)
        results["fast_profile_vtol"] = r
        print("\n".join(r.get("profile", [str(r.get("error"))])))


def _vertex(results: dict, solvers: list[str]) -> None:
    results["vertex"] = []
    print(f"{'plant':9s} {'solver':9s} {'wall s':>7s} {'peak MB':>8s} {'gamma*':>8s} {'claimed':>8s} {'certified':>9s} {'cert':>5s} {'max gain':>9s}")
    for plant in ("unicycle", "vtol"):
        for s in solvers:
            r = _run("vertex", plant, s, timeout=900)
            results["vertex"].append(r)
            if "error" in r:
                print(f"{plant:9s} {s:9s} error: {r['error']}")
                continue
            print(f"{plant:9s} {s:9s} {r['wall_s']:7.1f} {r['peak_mb']:8.0f} {r['gamma_star']:8.4f} {r['gamma_claimed']:8.4f} "
                  f"{r['gamma_certified']:9.4f} {str(r['certificate']):>5s} {r['max_gain']:9.1f}", flush=True)


if __name__ == "__main__":
    main()
