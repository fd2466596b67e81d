"""The paper's figures 1-6 as PNGs (matplotlib, Agg), ours beside the published where the paper has one.

* fig1_eigenvalues.png — eigenvalues of the ring matrices (45) for N = 30, sigma = 1..14
  (numerical eigvalsh beside the closed form 1 - (1/sigma) sum_l cos(2 pi k l / N));
* fig2_unicycle_graphs.png, fig5_vtol_graphs.png — the topologies of each family;
* fig3_unicycle_gains.png — entries of Ma(rho1), Mb(rho1) against rho1 (published; ours at
  rho2 = 0 and 1, dashed);
* fig4_unicycle_run.png, fig6_vtol_run.png — (a) states of every agent, (b) sigma(t),
  (c) control inputs, for the published controller and ours side by side; (d) gamma against
  the solver's iterations for our synthesis (read from the solver's progress).

Our controllers come from :func:`lpvctrl.synth.synthesize` (vertex mode) through the one synthesis
cache (:mod:`lpvctrl.synth.cache`, with the solver history), so repeated calls do not re-solve.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["make_figures", "our_controller", "FIGURES", "run_for_figure"]

FIGURES = ("1", "2", "3", "4", "5", "6")

STATE_LABELS = {
    "unicycle": ["$x_1$ forward (m)", "$x_2$ left (m)"],
    "vtol": ["$x_1$ horiz. velocity (ft/s)", "$x_2$ vert. velocity (ft/s)", "$x_3$ pitch rate (deg/s)",
             "$x_4$ pitch angle (deg)"],
}
INPUT_LABELS = {
    "unicycle": ["$u_1 = v$ (m/s)", r"$u_2 = \omega$ (rad/s)"],
    "vtol": ["$u_1$ collective (model units)", "$u_2$ cyclic (model units)"],
}
#: the runs of figs 4 and 6: duration (s), disturbance (MATH §5.5 / §6); rho(t) and the switching
#: period are the example plant files' [schedule] tables
RUNS = {
    "unicycle": {"duration": 10.0, "disturbance": "step:1.0:0"},
    "vtol": {"duration": 100.0, "disturbance": "pulse:0.5:0:5"},
}


def _figure(**kw):
    """A matplotlib Figure outside pyplot: no global backend is chosen (library code never calls
    ``matplotlib.use``) and nothing is left open; it saves through the Agg canvas."""
    from matplotlib.figure import Figure

    return Figure(**kw)


def _save(fig, path: Path) -> Path:
    from lpvctrl.atomic import save_figure

    return save_figure(fig, path)


# ----------------------------------------------------------------------------- our synthesis
def our_controller(plant_name: str, cache_dir: Path, synthesis: bool = True):
    """(controller, history) of our synthesis for the plant, from the cache or by solving.
    history: list of (iteration, gamma). Returns (None, []) when synthesis is off."""
    if not synthesis:
        return None, []
    import dataclasses

    from lpvctrl.synth.cache import cached_synthesis
    from lpvctrl.synth.pipeline import CertificationError

    try:
        ctrl, hist, _ = cached_synthesis(plant_name, cache_dir, mode="vertex", progress=True)
        ctrl = dataclasses.replace(ctrl, info=dict(ctrl.info, figure_note="certificate passed"))
        return ctrl, hist
    except CertificationError as exc:  # never cached; shown with the failure on the figure
        res = exc.result
        failed = [ln.strip() for ln in str(exc).splitlines() if "[FAIL]" in ln]
        note = "certificate FAILED: " + "; ".join(f.split()[1] for f in failed)
        return dataclasses.replace(res.controller, info=dict(res.controller.info, figure_note=note)), res.history


def run_for_figure(plant_name: str, controller, seed: int = 0):
    """The run shown in figs 4 / 6 (RUNS[plant_name]), recorded at <= ~2000 samples."""
    from lpvctrl.netsim.network import Network, default_step, network_patterns, run
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim.signals import parse_disturbance

    plant = load_plant(plant_name)
    spec = RUNS[plant_name]
    pats, eig, _ = network_patterns(plant)
    h = default_step(Network(plant, controller, pats, eig))
    rec = max(1, int(spec["duration"] / h / 2000))
    return run(plant, controller, duration=spec["duration"], seed=seed,
               disturbance=parse_disturbance(spec["disturbance"]), record_every=rec)


# ----------------------------------------------------------------------------- figures
def fig1(out: Path) -> Path:
    from lpvctrl.model.patterns import circulant

    N = 30
    fig = _figure(figsize=(7, 4))
    ax = fig.subplots()
    for s in range(1, (N - 1) // 2 + 1):
        lam = np.linalg.eigvalsh(circulant(N, s))
        k = np.arange(N)[:, None]
        closed = 1 - np.cos(2 * np.pi * k * np.arange(1, s + 1)[None] / N).sum(axis=1) / s
        ax.plot(np.full(N, s), lam, "o", ms=5, mfc="none", color="C0", label="eigvalsh (ours)" if s == 1 else None)
        ax.plot(np.full(N, s), np.sort(closed), "x", ms=4, color="C3", label="closed form (45)" if s == 1 else None)
    ax.axhline(0, color="k", lw=0.6)
    ax.axhline(2, color="k", lw=0.6, ls="--")
    ax.set_xlabel(r"$\sigma$ (neighbours on each side)")
    ax.set_ylabel(r"eigenvalue $\lambda$ of $P^\sigma$ (dimensionless)")
    ax.set_title("Fig. 1: eigenvalues of the ring matrices (45), N = 30; all in [0, 2]")
    ax.legend(loc="upper right")
    fig.tight_layout()
    return _save(fig, out / "fig1_eigenvalues.png")


def _graphs(plant_name: str, title: str, path: Path) -> Path:
    from lpvctrl.model.plantfile import load_plant

    fam = load_plant(plant_name).patterns
    N, m = fam.N, fam.m
    fig = _figure(figsize=(3.2 * m, 3.4))
    axes = fig.subplots(1, m)
    ang = np.pi / 2 - 2 * np.pi * np.arange(N) / N
    xy = np.c_[np.cos(ang), np.sin(ang)]
    for s, ax in enumerate(np.atleast_1d(axes)):
        P = fam.matrices[s]
        for i in range(N):
            for j in range(i + 1, N):
                if P[i, j] != 0:
                    ax.plot(*xy[[i, j]].T, "-", color="C0", lw=1.5)
                    mid = xy[[i, j]].mean(axis=0)
                    ax.text(*mid, f"{P[i, j]:g}", fontsize=7, color="C7", ha="center")
        ax.plot(*xy.T, "o", ms=18, color="white", mec="C3")
        for i in range(N):
            ax.text(*xy[i], str(i + 1), ha="center", va="center")
        ax.set_title(f"$P^{s + 1}$: {fam.names[s]}\n" r"$\lambda$ = " + ", ".join(f"{0.0 if abs(v) < 1e-12 else v:.3g}" for v in np.sort(fam.eigenvalues[s])),
                     fontsize=8)
        ax.set_aspect("equal")
        ax.axis("off")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def fig2(out: Path) -> Path:
    return _graphs("unicycle", "Fig. 2: topologies of the unicycle network (N = 5), edge weights P_ij",
                   out / "fig2_unicycle_graphs.png")


def fig5(out: Path) -> Path:
    return _graphs("vtol", "Fig. 5: topologies of the VTOL network (N = 4), edge weights P_ij",
                   out / "fig5_vtol_graphs.png")


def fig3(out: Path, ours=None) -> Path:
    from lpvctrl.paper.published import published_controller

    pub = published_controller("unicycle")
    r1 = np.linspace(-5, 5, 101)
    fig = _figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
    for ax, key in zip(axes, ("Ma", "Mb")):
        G = pub.at_many(np.c_[r1, np.zeros_like(r1)])[key]
        for a in range(2):
            for b in range(2):
                c = f"C{2 * a + b}"
                ax.plot(r1, G[:, a, b], "-", color=c, label=f"published ({a + 1},{b + 1})")
                if ours is not None:
                    for r2, ls in ((0.0, "--"), (1.0, ":")):
                        Go = ours.at_many(np.c_[r1, np.full_like(r1, r2)])[key]
                        ax.plot(r1, Go[:, a, b], ls, color=c,
                                label=f"ours ({a + 1},{b + 1}), $\\rho_2$={r2:g}")
        ax.set_xlabel(r"$\rho_1$ = yaw rate (rad/s)")
        ax.set_ylabel(f"entries of ${key[0]}_{key[1]}(\\rho_1)$ (1/s)")
        ax.set_title(f"{key}: published (solid)" + ("; ours dashed ρ2=0, dotted ρ2=1" if ours is not None else ""))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6, ncol=2)
    fig.suptitle("Fig. 3: unicycle controller matrices against the scheduling parameter")
    fig.tight_layout()
    return _save(fig, out / "fig3_unicycle_gains.png")


def published_certified(plant_name: str):
    """The paper's published gains with their whole-box certificate attached, so that the figure can
    say what it covers (:func:`lpvctrl.netsim.network.published_certified`, as ``lpvctrl simulate``
    does; the bare gains if it does not pass)."""
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim.network import published_certified as certified
    from lpvctrl.paper.published import published_controller

    return certified(published_controller(plant_name), load_plant(plant_name))


def _run_figure(plant_name: str, number: int, out: Path, ours, history) -> Path:
    cols = [("published", published_certified(plant_name))]
    if ours is not None:
        cols.append(("our", ours))
    runs = [(name, run_for_figure(plant_name, c)) for name, c in cols]
    n = runs[0][1].x.shape[2]
    nu = runs[0][1].u.shape[2]
    rows = n + 1 + nu
    fig = _figure(figsize=(6.5 * 2, 1.7 * rows + 2.6))
    gs = fig.add_gridspec(rows + 2, 2, height_ratios=[1] * rows + [0.25, 1.4])
    spec = RUNS[plant_name]
    import textwrap

    from lpvctrl.netsim.coverage import coverage_summary, run_coverage

    for c, (name, res) in enumerate(runs):
        t = res.t
        ctrl = cols[c][1]
        # what the controller's certificate covers and whether this run stayed inside it
        cover = "\n".join(textwrap.wrap(coverage_summary(run_coverage(res, ctrl)), 90))
        gtxt = f", γ = {ctrl.gamma:.3g}" if ctrl.gamma is not None else ""
        note = dict(ctrl.info).get("figure_note", "")
        if note and note != "certificate passed":
            gtxt += f" ({note})"
        for j in range(n):
            ax = fig.add_subplot(gs[j, c])
            ax.plot(t, res.x[:, :, j], lw=0.9)
            ax.set_ylabel(STATE_LABELS[plant_name][j], fontsize=8)
            if j == 0:
                ax.set_title(f"{name} controller{gtxt}\n{cover}\n(a) states of every agent", fontsize=8)
            ax.grid(alpha=0.3)
        ax = fig.add_subplot(gs[n, c])
        ax.step(t, res.sigma + 1, where="post", color="k", lw=0.8)
        ax.set_ylabel(r"$\sigma(t)$ (topology)", fontsize=8)
        ax.set_yticks(range(1, int(res.sigma.max()) + 2) if res.sigma.size else [1])
        ax.set_title(f"(b) switching signal, resampled every {runs[0][1].meta['switch_period']} s", fontsize=9)
        for j in range(nu):
            ax = fig.add_subplot(gs[n + 1 + j, c])
            ax.plot(t, res.u[:, :, j], lw=0.9)
            ax.set_ylabel(INPUT_LABELS[plant_name][j], fontsize=8)
            if j == 0:
                ax.set_title("(c) control effort of every agent", fontsize=9)
            ax.grid(alpha=0.3)
        ax.set_xlabel("time t (s)")
    ax = fig.add_subplot(gs[rows + 1, :])
    if history:
        it, g = np.array(history).T
        ax.semilogy(it, g, "o-", ms=3)
        ax.set_xlabel("solver iteration")
        ax.set_ylabel(r"objective $\gamma$ (dimensionless)")
        ax.set_title(f"(d) our synthesis: γ against the solver's iterations (final {g[-1]:.4g})", fontsize=9)
        ax.grid(alpha=0.3, which="both")
    else:
        ax.text(0.5, 0.5, "(d) no synthesis history (run without --no-synthesis)", ha="center", va="center")
        ax.axis("off")
    fig.suptitle(f"Fig. {number}: {plant_name} network, disturbance {spec['disturbance']}, random initial state "
                 "(seed 0)", fontsize=10)
    fig.tight_layout()
    return _save(fig, out / f"fig{number}_{plant_name}_run.png")


def make_figures(out: str | Path = "renders/figures", only=None, synthesis: bool = True,
                 cache_dir: str | Path | None = None) -> list[Path]:
    """Write the figures (ids in FIGURES, default all) under ``out``; returns the paths.

    Our controllers come from the one synthesis cache ``cache_dir`` (default
    :func:`lpvctrl.synth.cache.default_cache_dir`, shared with the demo and the examples table)."""
    out = Path(out)
    want = list(FIGURES) if not only else [str(f).removeprefix("fig") for f in only]
    bad = [f for f in want if f not in FIGURES]
    if bad:
        raise ValueError(f"figures: unknown ids {bad}; expected some of {list(FIGURES)}")
    from lpvctrl.synth.cache import default_cache_dir

    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    paths = []
    if "1" in want:
        paths.append(fig1(out))
    if "2" in want:
        paths.append(fig2(out))
    if "5" in want:
        paths.append(fig5(out))
    if "3" in want or "4" in want:
        ours_u, hist_u = our_controller("unicycle", cache, synthesis)
        if "3" in want:
            paths.append(fig3(out, ours_u))
        if "4" in want:
            paths.append(_run_figure("unicycle", 4, out, ours_u, hist_u))
    if "6" in want:
        ours_v, hist_v = our_controller("vtol", cache, synthesis)
        paths.append(_run_figure("vtol", 6, out, ours_v, hist_v))
    return paths
