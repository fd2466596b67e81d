"""Campaign reports: histograms of ||z||/||w|| against the certified gamma, the worst scenarios
with a replay command each, failures, and a markdown summary.

:func:`replay` reruns one stored scenario from the spec recorded in the results (the task is a
pure function of the scenario, so the run file it writes is byte-identical on every replay and
its metrics equal the stored ones).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from lpvctrl.atomic import atomic_output, save_figure, write_json_atomic
from lpvctrl.campaign.spec import spec_from_dict
from lpvctrl.campaign.store import open_results
from lpvctrl.campaign.tasks import STATUS, resolve_engine

__all__ = ["make_report", "replay", "scenario_of"]


def _spec_of(ds):
    return spec_from_dict(json.loads(ds.attrs["spec"]), source=ds.attrs.get("spec_source", "<results>"))


def scenario_of(results: str | Path, index: int) -> dict[str, Any]:
    ds = open_results(results)
    return _spec_of(ds).scenario(int(index))


def replay(results: str | Path, index: int, out: str | Path) -> dict[str, Any]:
    """Rerun scenario ``index`` of ``results`` and write its run to ``out`` (.npz; a physics
    engine also writes a video beside it). Returns {"scenario", "metrics", "stored", "match"}."""
    out = Path(out)
    if out.suffix != ".npz":
        raise ValueError(f"--out: expected a run file name ending in .npz, given {str(out)!r}")
    if not out.parent.is_dir():
        raise ValueError(f"--out: the folder {str(out.parent)!r} does not exist")
    ds = open_results(results)
    spec = _spec_of(ds)
    if not 0 <= int(index) < spec.size:
        raise ValueError(f"--index: expected a scenario index in [0, {spec.size - 1}], given {index}")
    from lpvctrl.campaign.runner import campaign_context

    sc = spec.scenario(int(index))
    eng = resolve_engine(spec.engine)
    m = dict(eng.fn(sc, campaign_context(spec), save=str(out.with_suffix(""))))
    m.pop("_diverged", None)
    pos = np.unravel_index(int(index), spec.shape)
    stored = {k: float(ds[k].values[pos]) for k in eng.metrics}
    match = all((math.isnan(stored[k]) and math.isnan(m.get(k, math.nan))) or stored[k] == m.get(k)
                for k in eng.metrics) if bool(ds["done"].values[pos]) else None
    return {"scenario": sc, "metrics": m, "stored": stored, "match": match}


def _flat_params(ds, spec, idx: int) -> dict[str, Any]:
    sc = spec.scenario(idx)
    varying = list(spec.grid) + [k for k in spec.random_values()]
    return {k: sc[k] for k in varying}


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def make_report(results: str | Path, out_dir: str | Path, *, worst: int = 10, replay_worst: int = 0,
                bins: int = 40) -> list[Path]:
    """Write the report of ``results`` into ``out_dir``: ratio_hist.png, ratio_by_axis.png,
    summary.md, summary.json (and, with replay_worst = k, the k worst runs as worst_<i>.npz)."""
    from matplotlib.figure import Figure

    for flag, v in (("--worst", worst), ("--replay-worst", replay_worst), ("bins", bins)):
        if isinstance(v, bool) or not isinstance(v, int) or v < (1 if flag == "bins" else 0) or v > 10**6:
            raise ValueError(f"{flag}: expected a non-negative count (at most 10^6), given {v!r}")  # -5 listed 43
    results = Path(results)
    out_dir = Path(out_dir)
    ds = open_results(results)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out: {str(out_dir)!r} exists and is not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    spec = _spec_of(ds)
    eng = resolve_engine(spec.engine)
    gamma = float(ds.attrs.get("gamma_certified", math.nan))
    st = ds["status"].values.reshape(-1)
    ratio = ds["ratio"].values.reshape(-1) if "ratio" in ds else np.full(st.shape, np.nan)
    ok = (st == 0) & np.isfinite(ratio)
    counts = {STATUS[k]: int((st == k).sum()) for k in STATUS if (st == k).any()}
    zero_init = (spec.scenario(0).get("initial", "zero") == "zero" and "initial" not in spec.grid
                 and "initial" not in spec.random)
    paths = []

    # histogram of the ratio against gamma
    fig = Figure(figsize=(7.5, 4.2))
    ax = fig.add_subplot(1, 1, 1)
    cov = (ds["covered"].values.reshape(-1) == 1) if "covered" in ds else np.full(st.shape, zero_init)
    if ok.any():
        edges = np.histogram_bin_edges(ratio[ok], bins=bins)
        if math.isfinite(gamma):
            edges = np.linspace(0.0, max(float(ratio[ok].max()), gamma) * 1.05, bins + 1)
        for sel, col, kind, lab in ((ok & cov, "tab:blue", "stepfilled", "inside the certificate's coverage"),
                                    (ok & ~cov, "tab:orange", "step", "outside it (exchange/loss, mismatch or x0 != 0)")):
            if sel.any():
                ax.hist(ratio[sel], bins=edges, color=col, alpha=0.6 if kind == "stepfilled" else 1.0,
                        histtype=kind, lw=2, label=f"{int(sel.sum())} {lab}")
    if math.isfinite(gamma):
        ax.axvline(gamma, color="tab:red", lw=2, label=f"certified gamma = {gamma:.4g}")
    ax.set_xlabel("||z||_2 / ||w||_2")
    ax.set_ylabel("scenarios")
    ax.set_title(f"campaign {spec.name}: {int((st >= 0).sum())} of {spec.size} scenarios ran, engine {spec.engine}")
    ax.legend(loc="upper right", fontsize=8)
    paths.append(save_figure(fig, out_dir / "ratio_hist.png"))

    # ratio / gamma by grid axis (box per value)
    if spec.grid and ok.any():
        fig = Figure(figsize=(4.0 * len(spec.grid), 3.8))
        for j, (k, vals) in enumerate(spec.grid.items()):
            axk = fig.add_subplot(1, len(spec.grid), j + 1)
            r = ds["ratio"].where(ds["status"] == 0)
            data = [np.asarray(r.sel({k: v}).values).ravel() for v in vals]
            data = [d[np.isfinite(d)] for d in data]
            axk.boxplot([d if d.size else [np.nan] for d in data], tick_labels=[_fmt(v) for v in vals])
            if math.isfinite(gamma):
                axk.axhline(gamma, color="tab:red", lw=1.5)
            axk.set_xlabel(k)
            axk.set_ylabel("||z|| / ||w||")
        fig.suptitle("ratio by grid axis (red: certified gamma)")
        paths.append(save_figure(fig, out_dir / "ratio_by_axis.png"))

    # worst scenarios: diverged first, then by ratio
    key = np.where(st == 1, np.inf, np.where(ok, ratio, -np.inf))
    order = [int(i) for i in np.argsort(-key, kind="stable") if key[i] > -np.inf][:worst]
    stem = f"{results.name}"
    rows = []
    for rank, i in enumerate(order, 1):
        pos = np.unravel_index(i, spec.shape)
        m = {k: float(ds[k].values[pos]) for k in eng.metrics}
        cmd = f"lpvctrl campaign-replay {results} --index {i} --out worst_{rank}.npz"
        rows.append({"rank": rank, "index": i, "status": STATUS[int(st[i])], "metrics": m,
                     "params": _flat_params(ds, spec, i), "replay": cmd})
    for row in rows[:replay_worst]:
        rep = replay(results, row["index"], out_dir / f"worst_{row['rank']}.npz")
        row["replayed"] = {"file": f"worst_{row['rank']}.npz", "metrics_match": rep["match"]}
        paths.append(out_dir / f"worst_{row['rank']}.npz")
    errors = ds.attrs.get("errors", {})

    stats = {}
    for k in eng.metrics:
        v = ds[k].values.reshape(-1)[st == 0]
        v = v[np.isfinite(v)]
        if v.size:
            stats[k] = {"min": float(v.min()), "median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
                        "max": float(v.max()), "count": int(v.size)}
    cov = (ds["covered"].values.reshape(-1) == 1) if "covered" in ds else np.full(st.shape, zero_init)
    above = int((ratio[ok & cov] > gamma).sum()) if math.isfinite(gamma) else None
    summ_cov = {"covered_ran": int((ok & cov).sum()), "outside_coverage_ran": int((ok & ~cov).sum())}
    summ = {"results": str(results), "name": spec.name, "engine": spec.engine, "scenarios": spec.size,
            "dims": dict(zip(spec.dims, spec.shape)), "status": counts, "gamma_certified": gamma,
            "gamma_covers": ds.attrs.get("gamma_covers"), "zero_initial_state": zero_init,
            "ratio_above_gamma": above, **summ_cov, "stats": stats, "worst": rows, "failures": errors,
            "controller": ds.attrs.get("controller"), "controller_sha256": ds.attrs.get("controller_sha256"),
            "lpvctrl_version": ds.attrs.get("lpvctrl_version"), "git_commit": ds.attrs.get("git_commit"),
            "seconds_total": float(np.nansum(ds["seconds"].values))}
    paths.append(write_json_atomic(summ, out_dir / "summary.json"))

    L = [f"# Campaign `{spec.name}`", "", spec.description, "",
         f"- engine `{spec.engine}`, plant `{spec.plant}`, controller `{spec.controller}` "
         f"(sha256 {str(ds.attrs.get('controller_sha256'))[:12]}), lpvctrl {ds.attrs.get('lpvctrl_version')}, "
         f"commit {str(ds.attrs.get('git_commit'))[:12]}",
         f"- sweep: {' x '.join(f'{k} ({n})' for k, n in zip(spec.dims, spec.shape))} = {spec.size} scenarios; "
         f"fixed: {', '.join(f'{k} = {_fmt(v)}' for k, v in spec.fixed.items()) or 'none'}",
         f"- outcomes: {', '.join(f'{v} {k}' for k, v in counts.items())}; task time {summ['seconds_total']:.1f} s "
         "summed over workers",
         f"- certified gamma: {_fmt(gamma)}. It covers: {ds.attrs.get('gamma_covers')}.",
         ]
    if math.isfinite(gamma):
        inside = ("a scenario is inside the coverage when it starts from zero initial state, runs the plant's "
                  "own delay tau(rho(t)) and one common rho(t) in the box and rate bound: its ratio is then a "
                  "lower bound on the gain gamma bounds and must stay below gamma. Sampled exchanges with "
                  "loss and jitter, per-agent mismatch and nonzero initial states are outside it: a ratio above "
                  "gamma there is no counterexample")
        mx = float(np.max(ratio[ok & cov])) / gamma if (ok & cov).any() else math.nan
        mo = float(np.max(ratio[ok & ~cov])) / gamma if (ok & ~cov).any() else math.nan
        L.append(f"- coverage: {inside}. Inside: {summ_cov['covered_ran']} scenarios ran, {above} above gamma, "
                 f"largest ratio / gamma = {mx:.4f}; outside: {summ_cov['outside_coverage_ran']} ran, "
                 f"largest ratio / gamma = {mo:.4f}.")
    L += ["", "![ratio histogram](ratio_hist.png)", ""]
    if spec.grid and ok.any():
        L += ["![ratio by axis](ratio_by_axis.png)", ""]
    L += ["## Metrics (scenarios that ran)", "", "| metric | min | median | p95 | max | n |", "|---|---|---|---|---|---|"]
    for k, s in stats.items():
        L.append(f"| {k} | {s['min']:.4g} | {s['median']:.4g} | {s['p95']:.4g} | {s['max']:.4g} | {s['count']} |")
    L += ["", f"## Worst {len(rows)} scenarios", ""]
    if rows:
        pk = list(rows[0]["params"])
        L.append("| rank | index | status | ratio | " + " | ".join(pk) + " | replay |")
        L.append("|" + "---|" * (5 + len(pk)))
        for r in rows:
            L.append(f"| {r['rank']} | {r['index']} | {r['status']} | {_fmt(r['metrics'].get('ratio', math.nan))} | "
                     + " | ".join(_fmt(r["params"][k]) for k in pk) + f" | `{r['replay']}` |")
        if any("replayed" in r for r in rows):
            L += ["", "Replayed here: " + ", ".join(
                f"`{r['replayed']['file']}` (metrics match the store: {r['replayed']['metrics_match']})"
                for r in rows if "replayed" in r) + "."]
        L += ["", "A replay reruns the scenario from the spec stored in the results; the run file is "
              "byte-identical on every replay (the task is a pure function of the scenario)."]
    L += ["", f"## Failures ({len(errors)})", ""]
    for i, e in list(errors.items())[:20]:
        L.append(f"- scenario {i}: {e}")
    if not errors:
        L.append("none")
    md = out_dir / "summary.md"
    with atomic_output(md) as tmp:
        Path(tmp).write_text("\n".join(L) + "\n")
    paths.append(md)
    return paths
