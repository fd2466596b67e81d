"""Write the measured and derived parts of the documentation from their sources.

    python docs/gen_pages.py            # rewrite every generated block in README.md and docs/*.md
    python docs/gen_pages.py --check    # exit 1 and name the stale files (tests/test_docs.py does this)

A page holds a generated block between two comments::

    <!-- BEGIN generated: NAME (python docs/gen_pages.py; do not edit by hand) -->
    ...
    <!-- END generated: NAME -->

and NAME is one of :data:`GENERATORS`. The sources are the benchmark files
``bench/results/*.json``, the committed run files under ``renders/`` (physics runs, fidelity
reports, the falsifier's results, the V-K controllers), the argparse parsers of ``lpvctrl`` and
``python -m sim.*`` (their ``--help``) and the module docstrings of ``lpvctrl/`` and ``sim/``.
No number in a generated block is typed by hand: rerun a benchmark, then this script.
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import io
import json
import math
import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

BEGIN = "<!-- BEGIN generated: {name} (python docs/gen_pages.py; do not edit by hand) -->"
END = "<!-- END generated: {name} -->"
_BLOCK = re.compile(r"<!-- BEGIN generated: (?P<name>[\w-]+) [^\n]*-->\n(?P<body>.*?)<!-- END generated: (?P=name) -->",
                    re.S)
#: help text width of the CLI reference (argparse reads $COLUMNS)
HELP_COLUMNS = 100


# ---------------------------------------------------------------- formatting helpers

def _load(root: Path, rel: str) -> dict:
    path = root / rel
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{rel}: the generated documentation needs this file; run the script "
                                f"that writes it (see docs/results.md)") from None


def g(x, digits: int = 4) -> str:
    """A number with ``digits`` significant digits; '—' for None/NaN."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return str(x)
    return f"{x:.{digits}g}"


def f(x, decimals: int = 1) -> str:
    """A number with ``decimals`` decimals; '—' for None/NaN."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return f"{x:.{decimals}f}"


def _cell(text) -> str:
    """A table cell: '|' escaped outside code spans (Python-Markdown keeps a code span's '|' as it is)."""
    parts = str(text).split("`")
    return "`".join(p if i % 2 else p.replace("|", "\\|") for i, p in enumerate(parts))


def table(header: list[str], rows: list[list[str]]) -> str:
    esc = [[_cell(c) for c in r] for r in rows]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in esc]
    return "\n".join(lines) + "\n"


def source(*rels: str) -> str:
    return "Source: " + ", ".join(f"`{r}`" for r in rels) + ".\n"


# ---------------------------------------------------------------- results from bench/results and renders

def _fast_row(rows: list[dict], plant: str, kind: str, condition: bool) -> dict:
    for r in rows:
        if r.get("plant") == plant and r.get("certificate_kind") == kind and r.get("condition") == condition:
            return r
    raise KeyError(f"bench/results/synthesis.json: no 'fast' row for {plant} {kind} condition={condition}")


def _vk_files(root: Path) -> list[tuple[str, dict]]:
    return [(p.relative_to(root).as_posix(), json.loads(p.read_text()))
            for p in sorted((root / "renders" / "controllers_vk").glob("*.json"))]


def gen_results_headline(root: Path) -> str:
    syn = _load(root, "bench/results/synthesis.json")
    vk = _vk_files(root)
    rows = []
    for plant in ("unicycle", "vtol"):
        r = _fast_row(syn["fast"], plant, "fast", True)
        best = min((d for _, d in vk if d["plant"] == plant), key=lambda d: d["gamma"], default=None)
        fal = _load(root, f"renders/campaigns/falsify/{plant}_published.json")
        rows.append([plant, g(r["gamma_star"]), g(r["gamma_claimed"]), f"**{g(r['gamma_certified'])}**",
                     g(best["gamma"]) + (f" ({best['info']['vk'].get('functional', 'jensen')})" if best else ""),
                     g(fal["gamma_certified"], 5), g(fal["gamma_found"], 5)])
    out = table(["plant", "γ* (synthesis)", "γ claimed", "γ certified, whole box", "best certified (V-K)",
                 "paper's published gains, certified", "falsifier's lower bound for those gains"], rows)
    return out + ("\nWhole box: every ρ in the plant file's box and every rate within its bounds, "
                  "τ̇ = ∇τ·ρ̇, one common ρ, λ ∈ [0, 2] (any N, any switching in the family). "
                  + source("bench/results/synthesis.json", "renders/controllers_vk/*.json",
                           "renders/campaigns/falsify/*_published.json"))


def _label(text: str) -> str:
    """``plant: --flag --flag (note)`` with the flags as code."""
    head, sep, rest = text.partition(": ")
    if not rest.startswith("--"):
        return text
    flags, _, note = rest.partition(" (")
    return f"{head}{sep}`{flags}`" + (f" ({note}" if note else "")


def gen_synthesis_speed(root: Path) -> str:
    syn = _load(root, "bench/results/synthesis.json")
    rows = []
    for r in syn["fast"] + syn["fast_grid"]:
        rows.append([_label(r["label"]), f(r.get("median_wall_s"), 1), f(r.get("median_process_s"), 1),
                     f(r.get("median_cpu_s"), 1), f(r.get("peak_mb"), 0), g(r.get("gamma_certified")),
                     f(r.get("loadavg"), 1)])
    return (table(["case", "median wall s (in process)", "whole process s", "CPU s", "peak MB",
                   "certified γ (whole box)", "load average"], rows)
            + f"\nMeasured {syn['date']} ({syn['machine']}); medians of the repeats. "
            + source("bench/results/synthesis.json (fast, fast_grid)"))


def gen_synthesis_solvers(root: Path) -> str:
    syn = _load(root, "bench/results/synthesis.json")
    rows = []
    for r in syn["vertex"]:
        if "plant" not in r:
            continue
        rows.append([r["plant"], r["solver"], f(r["wall_s"], 1), f(r["peak_mb"], 0), g(r["gamma_star"]),
                     g(r["gamma_claimed"]), g(r["gamma_certified"]), f(r["max_gain"], 1)])
    g50 = syn["grid_vtol_50"]
    rows.append([f"vtol, grid {g50['grid']}", g50["solver"], f(g50["wall_s"], 0), f(g50["peak_mb"], 0),
                 g(g50["gamma_star"]), g(g50["gamma_claimed"]), g(g50["gamma_certified"]), f(g50["max_gain"], 1)])
    return (table(["plant", "solver", "wall s (synthesis + full certificate)", "peak MB", "γ*", "γ claimed",
                   "γ certified", "largest gain"], rows)
            + "\nThe vertex rows were measured before the analysis LMI took its reduced form (see "
              "the certificate page): their certified γ is a valid but looser bound than the `fast` rows'. "
            + source("bench/results/synthesis.json (vertex, grid_vtol_50)"))


def gen_synthesis_scaling(root: Path) -> str:
    syn = _load(root, "bench/results/synthesis.json")
    rows = [[g(r["N"]), f(r["synthesis_s"], 1), g(r["eig_s"], 3), g(r.get("family_s"), 3), g(r["gamma_star"]),
             f(r["peak_mb"], 0)] for r in syn["scaling"]]
    out = table(["N", "synthesis s", "dense eigenvalue range s", "pattern family s", "γ*", "peak MB"], rows)
    crow = []
    for r in syn["central"]:
        if "N" in r:
            crow.append([g(r["N"]), g(r["variables"]), f(r["solve_s"], 1), g(r["gamma"]), r["status"]])
        else:
            crow.append(["next N", "—", "—", "—", r.get("error", "")])
    out += "\nThe same problem posed centrally on the whole network (`lpvctrl.synth.central`):\n\n"
    out += table(["N", "variables", "solve s", "γ", "status"], crow)
    return out + "\n" + source("bench/results/synthesis.json (scaling, central)")


def gen_certificate_options(root: Path) -> str:
    cert = _load(root, "bench/results/certificate.json")
    out = ""
    for plant, rows in cert["plants"].items():
        body = []
        for name, r in rows.items():
            if "gamma" in r:
                body.append([name, g(r["gamma"]), r.get("solver") or "—", r.get("status") or "—",
                             f(r.get("seconds"), 0)])
            elif "dbar" in r:
                body.append([name, f"δ̄ = {', '.join(g(x, 3) for x in r['dbar'])} at γ {g(r['at_gamma'])}", "—",
                             f"{r['solves']} solves", f(r.get("seconds"), 0)])
            elif "gamma_box" in r:
                body.append([name, "error: " + r["error"].splitlines()[0] if r.get("error") else
                             f"γ* {g(r['gamma_star'])}, box {g(r['gamma_box'])}, grid {g(r['gamma_grid'])}",
                             "—", "—", f(r.get("seconds"), 0)])
            else:
                body.append([name, f"γ* {g(r.get('gamma_star'))}, claimed {g(r.get('gamma_claimed'))}", "—", "—",
                             f(r.get("seconds"), 0)])
        out += f"**{plant}**\n\n" + table(["certificate option", "γ", "solver", "status", "s"], body) + "\n"
    return out + f"Notes recorded with the run: {cert.get('notes', '')}\n\n" + source("bench/results/certificate.json")


def gen_vk(root: Path) -> str:
    rows = []
    for rel, d in _vk_files(root):
        vk = d["info"]["vk"]
        gam = vk["gammas"]
        rows.append([f"`{rel}`", d["plant"], vk.get("functional", "jensen"), g(len(gam) - 1),
                     " → ".join(g(x) for x in (gam[0], gam[-1])), f"**{g(d['gamma'])}**",
                     (d["info"].get("coverage") or {}).get("region", "—")])
    return (table(["controller file", "plant", "functional", "V-K rounds", "lifted γ: start → end",
                   "controller γ (certified)", "region"], rows)
            + "\n" + source("renders/controllers_vk/*.json (info.vk, gamma)"))


def gen_physics_design(root: Path) -> str:
    d = _load(root, "bench/results/physics_design.json")
    rows = [[r["robot"], r["controller"], r["option"], g(r["gamma"]), g(r["certified_gamma_whole_box"])]
            for r in d["rows"]]
    out = table(["robot", "controller", "certificate option", f"γ, grid {d['points_per_axis']}^s",
                 "controller's whole-box γ as designed"], rows)
    # the bench certifies the hold on the whole box (hold_certificate); older files: on a grid
    hold = [[h["plant"], g(h["gamma_no_hold"]), g(h["gamma"]), f"{h['hold_s']} s",
             h.get("region") or f"grid {h['points_per_axis']}^s: {h['covers']}", f"{h['seconds']:.0f} s"]
            for h in d["controller_hold"]]
    out += "\nThe controllers' own sample-and-hold on u, certified as a second delay (`hold_certificate`):\n\n"
    out += table(["plant", "γ without the hold", "γ with the hold", "hold", "region", "time"], hold)
    return out + "\n" + source("bench/results/physics_design.json")


_RUNS = [("renders/closedloop_unicycle_5.json", "default"), ("renders/closedloop_unicycle_30.json", "default"),
         ("renders/closedloop_vtol_4.json", "default"), ("renders/closedloop_diffdrive_5.json", "default"),
         ("renders/closedloop_unicycle_stress.json", "stress"), ("renders/closedloop_vtol_stress.json", "stress")]


def _coverage_text(c: dict) -> str:
    box = c.get("box") or {}
    parts = [", ".join(f"{n} ∈ [{g(lo, 3)}, {g(hi, 3)}]" for n, lo, hi in
                       zip(box.get("names", []), box.get("lower", []), box.get("upper", [])))]
    parts.append("|ρ̇| ≤ " + ", ".join(g(r, 3) for r in c.get("rate", [])))
    rate = c.get("delay_rate")
    parts.append(f"τ ≤ {g(c.get('tau_bar'), 3)} s, " + ("any delay rate" if str(rate) in ("inf", "any") else
                                                         f"|τ̇| ≤ {g(rate, 3)}" if isinstance(rate, (int, float))
                                                         else f"delay rate {rate}"))
    mm = c.get("mismatch") or []
    if any(m for m in mm):
        parts.append("mismatch ≤ " + ", ".join(g(m, 3) for m in mm) + f" ({c.get('mismatch_in')})")
    else:
        parts.append("no mismatch")
    lam = c.get("lam_range") or []
    if lam:
        parts.append(f"λ ∈ [{g(lam[0], 3)}, {g(lam[1], 3)}]: {c.get('network', '')}")
    parts.append(c.get("region", ""))
    return "; ".join(p for p in parts if p)


def gen_physics_runs(root: Path) -> str:
    rows, covers = [], {}
    for rel, kind in _RUNS:
        d = _load(root, rel)
        env = d.get("envelope") or {}
        cert = env.get("certificate") or {}
        if cert.get("plant"):
            covers.setdefault(cert["plant"], cert)
        left = []
        for name, q in (env.get("quantities") or {}).items():
            if not q.get("inside", True):
                left.append(f"{name} {g(q['max'], 3)} > {g(q['bound'], 3)} at {g(q['t_worst_violation'], 3)} s")
        rows.append([f"{d['robot']} ×{d['n_agents']}, {g(d['seconds'], 3)} s, {kind}", d.get("label", "—"),
                     f"{g(cert.get('gamma'), 4)} (`{cert.get('plant', '—')}`)",
                     ("**yes**" if env.get("inside") else "no") if env else "—",
                     f"{100 * env['fraction_inside']:.1f} %" if env.get("fraction_inside") is not None else "—",
                     "; ".join(left) or "—"])
    out = table(["run", "label", "γ (certificate of plant)", "inside", "time inside", "bounds left (worst)"], rows)
    out += "\nWhat each certificate covers (from the run files' `envelope.certificate`):\n\n"
    out += table(["certificate of plant", "covers"], [[f"`{k}`", _coverage_text(c)] for k, c in covers.items()])
    return out + "\n" + source(*(r for r, _ in _RUNS))


def gen_physics_envelope(root: Path) -> str:
    runs = [r for r, kind in _RUNS if kind == "default"]
    data = {r: _load(root, r) for r in runs}
    certified = [r for r in runs if data[r].get("label") == "certified"]
    names = []
    for r in certified:
        for n in data[r]["envelope"]["quantities"]:
            if n not in names:
                names.append(n)
    rows = []
    for n in names:
        row = [f"`{n}`"]
        for r in certified:
            q = data[r]["envelope"]["quantities"].get(n)
            if q is None:
                row += ["—", "—"]
                continue
            meas = g(q["max"], 3) if q.get("min") is None else f"[{g(q['min'], 3)}, {g(q['max'], 3)}]"
            b = q["bound"]
            bound = (f"[{g(b[0], 3)}, {g(b[1], 3)}]" if isinstance(b, list) and len(b) == 2 else
                     "none" if b is None or str(b).lower() in ("inf", "infinity")
                     else g(b, 3) if isinstance(b, (int, float)) else str(b))
            row += [meas, bound]
        rows.append(row)
    head = ["quantity"]
    for r in certified:
        d = data[r]
        head += [f"{d['robot']} ×{d['n_agents']}: measured", "bound"]
    return table(head, rows) + "\n" + source(*certified)


def gen_fidelity(root: Path) -> str:
    rows = []
    for robot in ("unicycle", "vtol", "diffdrive"):
        d = _load(root, f"renders/fidelity_{robot}.json")
        s = d["summary"]
        items = ", ".join(f"{k} = {g(v, 3)}" for k, v in s.items() if k not in ("target", "meets_target"))
        rows.append([robot, items, g(s.get("target"), 3), "yes" if s.get("meets_target") else "no"])
    return (table(["robot", "summary", "target", "meets target"], rows)
            + "\n" + source(*(f"renders/fidelity_{r}.json" for r in ("unicycle", "vtol", "diffdrive"))))


def gen_fidelity_trajectories(root: Path) -> str:
    """Per robot: the trajectory error of the LPV model against the rigid body by input amplitude."""
    out = ""
    for robot in ("unicycle", "vtol", "diffdrive"):
        rows = _load(root, f"renders/fidelity_{robot}.json")["trajectory"]
        keys = [k for k, v in rows[0].items() if not isinstance(v, (list, dict))]
        out += f"**{robot}**\n\n" + table(keys, [[g(r.get(k), 3) for k in keys] for r in rows]) + "\n"
    return out + ("Relative errors are fractions (0.025 = 2.5 %). "
                  + source(*(f"renders/fidelity_{r}.json (trajectory)" for r in ("unicycle", "vtol", "diffdrive"))))


def gen_netsim(root: Path) -> str:
    d = _load(root, "bench/results/netsim.json")
    rows = [[g(r["N"]), g(r["duration_s"], 3), f(r["wall_s"], 2), f(r["sim_over_wall"], 1),
             f(r["ns_per_agent_step"] / 1000, 2), f(r["peak_rss_MiB"], 0),
             f(r["cli_wall_s"], 2) if "cli_wall_s" in r else "—",
             f(r["cli_sim_over_wall"], 1) if "cli_sim_over_wall" in r else "—"] for r in d["runs"]]
    out = table(["N", "simulated s", "wall s", "× real time", "µs per agent-step", "peak MiB",
                 "`lpvctrl simulate`, whole process s", "whole process × real time"], rows)
    m = d["meta"]
    out += f"\nPlant {m['plant']}, controller {m['controller']}, {m['integrator']}; target {m['target']}.\n\n"
    a = _load(root, "bench/results/netsim_agents.json")
    rows = [[g(r["N"]), r["variant"], f(r["wall_s"], 2), f(r["vs_common"], 2), g(r["gain"]), g(r["tau_max"], 3),
             g(r["tau_bound"], 3)] for r in a["runs"]]
    out += "Per-agent scheduling and the sampled exchange (`bench/bench_netsim_agents.py`):\n\n"
    out += table(["N", "variant", "wall s", "time vs common", "‖z‖/‖w‖", "max τ", "τ bound"], rows)
    return out + f"\n{a['meta'].get('note', '')}. " + source("bench/results/netsim.json",
                                                             "bench/results/netsim_agents.json")


def gen_physics_speed(root: Path) -> str:
    d = _load(root, "bench/results/physics.json")
    rows = [[r["robot"], g(r["agents"]), r.get("controller", "published"),
             f(r["scene_build_s"], 2) if r.get("scene_build_s") is not None else "—", g(r["sim_seconds"], 3),
             f(r["loop_wall_s"], 2), f(r["realtime_factor"], 1),
             f(r["realtime_factor_cpu"], 1) if r.get("realtime_factor_cpu") else "—",
             {True: "inside", False: "left", None: "—"}[r.get("envelope_inside")]]
            for r in d["physics"]]
    out = table(["robot", "agents", "controller", "scene build s", "simulated s", "wall s (best)", "real-time factor (wall)",
                 "real-time factor (CPU)", "envelope"], rows)
    fam = [r for r in d["physics"] if r.get("family")]
    for r in fam:
        c = r["family"]
        ev = c.get("eigenvalues_closed_form") or c["eigenvalues"]
        out += (f"\n{r['agents']} {r['robot']}s: the {c['patterns']} patterns of their graph family have eigenvalues in "
                f"[{ev[0]:.4g}, {ev[1]:.4g}] (numerically [{c['eigenvalues'][0]:.3g}, {c['eigenvalues'][1]:.4g}]), "
                f"inside the certified range "
                f"{c['certified_lam_range']}: {'yes' if c['inside'] else 'NO'}; certified γ {g(r.get('certified_gamma'), 4)}.\n")
    if d.get("load_average"):
        out += f"\nLoad average during the run: {', '.join(f'{x:.1f}' for x in d['load_average'])} (2 cores).\n"
    rows = [[r["robot"], g(r["agents"]), r["size"], g(r["frames"]), f(r["fps"], 1)] for r in d["render"]]
    out += "\nRendering with encoding:\n\n" + table(["robot", "agents", "size", "frames", "frames/s"], rows)
    return out + f"\nMuJoCo {d['mujoco']}, MUJOCO_GL={d['machine'].get('MUJOCO_GL')}. " + source(
        "bench/results/physics.json")


def gen_render_speed(root: Path) -> str:
    d = _load(root, "bench/results/render.json")
    rows = [[f"{r['robot']} ×{r['agents']}", r["size"], f(r["no_panel"]["fps"], 1), f(r["panel"]["fps"], 1),
             f(r["panel"]["panel_ms_per_frame"], 1), f"{100 * r['panel_share_of_frame_time']:.1f} %"]
            for r in d["cases"]]
    return (table(["robot", "size", "no panel (frames/s)", "with panel (frames/s)", "panel ms per frame",
                   "panel / frame time"], rows)
            + f"\n{d['note']}; MUJOCO_GL={d['gl']}. " + source("bench/results/render.json"))


def gen_campaign_scale(root: Path) -> str:
    d = _load(root, "bench/results/campaign.json")
    rows = []
    for key in ("vtol_1_worker", "vtol_2_workers", "physics_2_workers"):
        r = d[key]
        rss = ", ".join(f(v, 0) for v in r["worker_peak_rss_mb"].values())
        rows.append([r["spec"], g(r["workers"]), f"{r['ran']} of {r['scenarios_total']}", f(r["scenarios_per_s"], 2),
                     f(r["task_s_mean"], 3), rss, f(r["store_bytes"] / 1e6, 2)])
    out = table(["spec", "workers", "scenarios run", "scenarios/s", "s per scenario", "peak MB per worker",
                 "store MB"], rows)
    extra = [["speed-up 1 → 2 workers", f"{d['speedup_1_to_2']:.2f}×"],
             ["VTOL 10^4 scenarios, extrapolated (2 workers)", f"{d['vtol_full_extrapolated_s'] / 3600:.2f} h"],
             ["physics 10^3 scenarios, extrapolated (2 workers)", f"{d['physics_full_extrapolated_s'] / 3600:.2f} h"]]
    ov = d.get("dask_overhead")
    if isinstance(ov, dict):
        ms = ov.get("ms_per_task") or ov.get("per_task_ms")
        if ms is not None:
            extra.append(["Dask overhead per task", f"{f(ms, 1)} ms"])
    out += "\n" + table(["what", "figure"], extra)
    return out + f"\nMeasured {d['date']}; {d['fraction_note']}. " + source("bench/results/campaign.json")


def gen_campaign_summary(root: Path) -> str:
    d = _load(root, "renders/campaigns/summary.json")
    r = d["stats"]["ratio"]
    ok = d["status"].get("ok", 0)
    rows = [["spec", f"`{d['name']}` (engine {d['engine']}, controller {d['controller']})"],
            ["sweep", " × ".join(f"{k} ({v})" for k, v in d["dims"].items()) + f" = {d['scenarios']} scenarios"],
            ["ran", f"{ok} ({', '.join(f'{v} {k}' for k, v in d['status'].items())})"],
            ["γ certified", g(d["gamma_certified"])],
            ["inside the coverage: ran, above γ", f"{d['covered_ran']}, {d['ratio_above_gamma']}"],
            ["outside the coverage: ran", g(d["outside_coverage_ran"])],
            ["‖z‖/‖w‖: median, p95, max", f"{g(r['median'])}, {g(r['p95'])}, {g(r['max'])}"],
            ["largest ‖z‖/‖w‖ / γ", g(r["max"] / d["gamma_certified"], 3)],
            ["task time summed over workers", f"{f(d['seconds_total'], 0)} s"]]
    return table(["what", "value"], rows) + "\n" + source("renders/campaigns/summary.json")


def gen_falsify(root: Path) -> str:
    rows = []
    for plant in ("unicycle", "vtol"):
        d = _load(root, f"renders/campaigns/falsify/{plant}_published.json")
        fp = d["frozen_peak"]
        rows.append([plant, d["controller"], f"**{g(d['gamma_found'])}**", g(fp["peak"]),
                     g(d["frozen_peak_design_range"]), g(d["gamma_certified"]), f(d["found_over_frozen"], 3),
                     f(d["found_over_certified"], 3), f"{d['simulations']} of {d['budget']}",
                     f"{g(d['duration'], 4)} s", g(d["integration_error"], 2)])
    return (table(["plant", "controller", "γ found (lower bound)", "frozen H∞ peak (network λ)",
                   "frozen peak, λ design range", "γ certified", "found / frozen", "found / certified",
                   "simulations", "horizon", "integration error"], rows)
            + "\n" + source("renders/campaigns/falsify/unicycle_published.json",
                            "renders/campaigns/falsify/vtol_published.json"))


def gen_env_policies(root: Path) -> str:
    """The evaluation of every baseline policy on the consensus env (bench_envs.py's ``policies``)."""
    d = _load(root, "bench/results/envs.json")
    ps = d.get("policies") or []
    if not ps:
        raise ValueError("bench/results/envs.json: no 'policies' (run python bench/bench_envs.py)")
    rows = [[p["policy"], g(p["final_consensus_error"], 3), f"{g(p['reduction'], 3)}×",
             f"{p['envelope_inside_runs']}/{len(p['seeds'])} runs ({p['envelope_fraction']:.0%})", g(p["effort"], 2),
             g(p["mean_return"], 3)] for p in ps]
    p0 = ps[0]
    out = table(["policy", "final consensus error", "peak / final", "envelope inside", "effort", "mean return"], rows)
    robot = p0.get("robot", "unicycle")
    return (out + f"\n{robot.capitalize()} ×{p0['agents']}, {g(p0['seconds'], 3)} s"
            + (" (the push at 4 s)" if robot == "unicycle" else "") + ", seeds "
            f"{', '.join(str(x) for x in p0['seeds'])}, means over the seeds. " + source("bench/results/envs.json"))


def gen_demo_times(root: Path) -> str:
    d = _load(root, "renders/demo_times.json")
    rows = [[k, f(v, 1)] for k, v in d["stages_s"].items()] + [["**total**", f"**{f(d['total_s'], 1)}**"]]
    jobs = d.get("ahead_jobs") or {}
    ahead = ("" if not jobs else "\nThe jobs of the first stage (two worker processes, the longest first; a job's "
             "results are read by its stage):\n\n" + table(["job", "wall s", "CPU s"], [
                 [k, f(v["wall_s"], 1), f(v["cpu_s"], 1)] for k, v in jobs.items()]))
    return (table(["stage", "wall s"], rows) + ahead
            + f"\nRobots: {', '.join(d['robots'])}; certified runs outside their envelope: "
              f"{len(d['certified_runs_outside'])}. " + source("renders/demo_times.json"))


# ---------------------------------------------------------------- CLI reference from the argparse parsers

def _capture_help(main, argv: list[str]) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        try:
            main(argv)
        except SystemExit as exc:
            if exc.code not in (0, None):
                raise RuntimeError(f"{argv}: --help exited {exc.code}") from None
    return buf.getvalue().rstrip() + "\n"


@contextlib.contextmanager
def _columns():
    before = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(HELP_COLUMNS)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = before


def gen_cli_lpvctrl(root: Path) -> str:
    from lpvctrl.app.cli import build_parser

    with _columns():
        parser = build_parser()
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        helps = {a.dest: a.help for a in sub._choices_actions}
        out = "```text\n" + parser.format_help().rstrip() + "\n```\n"
        for name, sp in sub.choices.items():
            out += f"\n### `lpvctrl {name}`\n\n{helps.get(name) or ''}\n\n```text\n{sp.format_help().rstrip()}\n```\n"
    return out


#: the ``python -m sim.*`` entry points, in the order of the reference
SIM_ENTRY_POINTS = ("sim.demo", "sim.closedloop", "sim.render", "sim.fidelity", "sim.compare", "sim.certified")


def gen_cli_sim(root: Path) -> str:
    import importlib

    os.environ.setdefault("MUJOCO_GL", "egl")  # the entry points' own default; --help loads no GL context
    out = ""
    with _columns():
        for mod in SIM_ENTRY_POINTS:
            m = importlib.import_module(mod)
            text = _capture_help(m.main, ["--help"])
            first = (m.__doc__ or "").strip().splitlines()[0] if m.__doc__ else ""
            out += f"\n### `python -m {mod}`\n\n{first}\n\n```text\n{text.rstrip()}\n```\n"
    return out.lstrip("\n")


# ---------------------------------------------------------------- module map from the docstrings

def _first_line(path: Path) -> str:
    doc = ast.get_docstring(ast.parse(path.read_text(), str(path))) or ""
    line = " ".join(doc.strip().split("\n\n")[0].split())
    line = re.sub(r":(?:func|class|mod|meth|attr|data|obj|exc):`", "`", line)  # Sphinx roles -> code
    return line.replace("``", "`").rstrip(":")


def gen_modules(root: Path) -> str:
    out = ""
    for pkg in ("lpvctrl", "sim"):
        rows = []
        for p in sorted((root / pkg).rglob("*.py")):
            if "__pycache__" in p.parts:
                continue
            rel = p.relative_to(root).as_posix()
            rows.append([f"`{rel}`", _first_line(p) or "—"])
        out += f"**{pkg}/**\n\n" + table(["module", "what it is (its docstring's first paragraph)"], rows) + "\n"
    return out + source("the module docstrings of lpvctrl/ and sim/")


# ---------------------------------------------------------------- limits from the code's constants

def gen_limits(root: Path) -> str:
    import importlib

    def const(mod: str, name: str):
        m = importlib.import_module(mod)
        if not hasattr(m, name):
            raise AttributeError(f"{mod}.{name}: the limits table reads this constant; update docs/gen_pages.py")
        return getattr(m, name)

    pf = "lpvctrl.model.plantfile"
    rows = [
        ["`LPVCTRL_MAX_MEMORY_GB`", g(const("lpvctrl.lmi.size", "DEFAULT_MAX_MEMORY_GB")),
         "estimated memory (GB) of one LMI problem, or of a simulation's recorded arrays"],
        ["`LPVCTRL_MAX_PLANT_BYTES`", g(const(pf, "MAX_PLANT_BYTES")), "size of a plant file (bytes)"],
        ["`LPVCTRL_SOLVER_TIME_LIMIT`", g(const("lpvctrl.lmi.solvers", "DEFAULT_TIME_LIMIT")),
         "seconds per solve (passed to " + ", ".join(sorted(const("lpvctrl.lmi.solvers", "_TIME_LIMIT_OPTION")))
         + ")"],
        ["`LPVCTRL_CACHE_DIR`", "`renders/cache`", "where the synthesis cache lives"],
    ]
    out = "Limits you can raise (environment variables):\n\n" + table(["variable", "default", "what"], rows)
    fixed = [
        ["dimensions n, nw, nu, nz, ny of a plant", g(const(pf, "MAX_DIM"))],
        ["scheduling parameters s (2^s vertices)", g(const(pf, "MAX_PARAMS"))],
        ["agents N of a pattern family", g(const(pf, "MAX_AGENTS"))],
        ["entries of a pattern family (m N²)", g(const(pf, "MAX_PATTERN_ENTRIES"))],
        ["controller file (bytes)", g(const("lpvctrl.model.controller", "MAX_CONTROLLER_BYTES"))],
        ["agents of `lpvctrl simulate`", g(const("lpvctrl.app.cli_simulate", "MAX_AGENTS"))],
    ]
    its = const("lpvctrl.lmi.solvers", "SOLVER_LIMITS")
    fixed += [[f"iterations of {k} (`{next(iter(v))}`)", g(next(iter(v.values())))] for k, v in its.items()]
    out += "\nFixed bounds, checked before anything is allocated or solved:\n\n" + table(["what", "at most"], fixed)
    return out + "\n" + source("lpvctrl/model/plantfile.py", "lpvctrl/model/controller.py", "lpvctrl/lmi/size.py",
                               "lpvctrl/lmi/solvers.py", "lpvctrl/app/cli_simulate.py")


def gen_run_file(root: Path) -> str:
    import importlib

    fields = importlib.import_module("lpvctrl.netsim.result").RESULT_FIELDS
    rows = []
    for k, v in fields.items():
        shape, _, what = v.partition(" ")
        rows.append([f"`{k}`", shape if shape.startswith("(") else "—", what if shape.startswith("(") else v])
    return table(["array", "shape", "what"], rows) + "\n" + source("lpvctrl/netsim/result.py (RESULT_FIELDS)")


GENERATORS = {
    "results-headline": gen_results_headline,
    "synthesis-speed": gen_synthesis_speed,
    "synthesis-solvers": gen_synthesis_solvers,
    "synthesis-scaling": gen_synthesis_scaling,
    "certificate-options": gen_certificate_options,
    "vk": gen_vk,
    "physics-design": gen_physics_design,
    "physics-runs": gen_physics_runs,
    "physics-envelope": gen_physics_envelope,
    "fidelity": gen_fidelity,
    "fidelity-trajectories": gen_fidelity_trajectories,
    "netsim": gen_netsim,
    "physics-speed": gen_physics_speed,
    "render-speed": gen_render_speed,
    "campaign-scale": gen_campaign_scale,
    "falsify": gen_falsify,
    "campaign-summary": gen_campaign_summary,
    "env-policies": gen_env_policies,
    "demo-times": gen_demo_times,
    "cli-lpvctrl": gen_cli_lpvctrl,
    "cli-sim": gen_cli_sim,
    "modules": gen_modules,
    "limits": gen_limits,
    "run-file": gen_run_file,
}


def pages(root: Path = ROOT) -> list[Path]:
    """Every file that may hold generated blocks: README.md and docs/**/*.md."""
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


def render(text: str, root: Path = ROOT, where: str = "<text>", cache: dict | None = None) -> str:
    """``text`` with every generated block rewritten from its source. ValueError on an unknown
    block name."""
    cache = {} if cache is None else cache

    def sub(m: re.Match) -> str:
        name = m.group("name")
        if name not in GENERATORS:
            raise ValueError(f"{where}: unknown generated block {name!r}; expected one of {sorted(GENERATORS)}")
        if name not in cache:
            cache[name] = GENERATORS[name](root).rstrip("\n") + "\n"
        return BEGIN.format(name=name) + "\n" + cache[name] + END.format(name=name)

    return _BLOCK.sub(sub, text)


def stale(root: Path = ROOT) -> list[str]:
    """The files whose generated blocks differ from what their sources give now."""
    cache: dict = {}
    out = []
    for p in pages(root):
        text = p.read_text()
        if render(text, root, p.relative_to(root).as_posix(), cache) != text:
            out.append(p.relative_to(root).as_posix())
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python docs/gen_pages.py", description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if a page is stale")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    if args.check:
        bad = stale(ROOT)
        for rel in bad:
            print(f"{rel}: generated blocks are stale; run python docs/gen_pages.py", file=sys.stderr)
        return 1 if bad else 0
    from lpvctrl.atomic import atomic_output

    cache: dict = {}
    new = {}
    for p in pages(ROOT):  # every block first, so that a source that fails leaves every page as it was
        text = p.read_text()
        out = render(text, ROOT, p.relative_to(ROOT).as_posix(), cache)
        if out != text:
            new[p] = out
    for p, text in new.items():
        with atomic_output(p) as tmp:
            tmp.write_text(text)
        print(f"wrote {p.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
