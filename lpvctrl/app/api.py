"""High-level tasks behind the CLI: synthesise to a file, certify a file, the examples table."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from lpvctrl.certify.certificate import Certificate, certify
from lpvctrl.model.controller import Controller, load_controller
from lpvctrl.model.plantfile import EXAMPLES, load_plant
from lpvctrl.paper.published import published_controller
from lpvctrl.lmi.solvers import CERTIFY_SOLVER, DEFAULT_SOLVER
from lpvctrl.synth.pipeline import SynthesisResult, synthesize

__all__ = ["synth_to_file", "certify_file", "examples_table", "certify_controller"]


def synth_to_file(plant: str, out: str | Path, *, mode: str = "vertex", grid: int | None = None,
                  solver: str = DEFAULT_SOLVER, certify_solver: str = CERTIFY_SOLVER, condition: bool = True,
                  progress: bool = True) -> SynthesisResult:
    """Synthesise for ``plant`` (name or file) and save the certified controller to ``out``.

    Nothing is written unless the certificate passes (CertificationError otherwise)."""
    out = Path(out)
    if out.suffix != ".json":
        raise ValueError(f"--out: expected a .json file name, got {str(out)!r}")
    p = load_plant(plant)
    res = synthesize(p, mode=mode, grid=grid, solver=solver, certify_solver=certify_solver, condition=condition,
                     progress=progress)
    info = dict(res.controller.info, plant_source=str(plant))
    res.controller = dataclasses.replace(res.controller, info=info)
    res.controller.save(out)
    return res


def certify_controller(ctrl: Controller, plant=None, *, solver: str = CERTIFY_SOLVER) -> Certificate:
    """Certify ``ctrl`` on ``plant`` (default: the plant recorded in the controller)."""
    if plant is None:
        plant = ctrl.info.get("plant_source", ctrl.plant_name)
    p = load_plant(plant) if isinstance(plant, (str, Path)) else plant
    from lpvctrl.lmi.synthesis import points_per_axis

    k = points_per_axis(p, ctrl.info.get("mode", "vertex"), ctrl.info.get("grid"))
    return certify(p, ctrl, synthesis_points_per_axis=k, solver=solver)


def certify_file(path: str | None, *, plant: str | None = None, solver: str = CERTIFY_SOLVER,
                 published: str | None = None) -> Certificate:
    """Certify a saved controller file, or with ``published`` the paper's published gains."""
    if (path is None) == (published is None):
        raise ValueError("certify: give either a controller file or --published {unicycle|vtol}, not both or neither")
    ctrl = published_controller(published) if published else load_controller(path)
    return certify_controller(ctrl, plant if plant is not None else (published or None), solver=solver)


def examples_table(out_dir: str | Path = "renders/controllers", *, solver: str = DEFAULT_SOLVER,
                   certify_solver: str = CERTIFY_SOLVER, published: bool = True, progress: bool = True,
                   cache_dir: str | Path | None = None) -> tuple[str, dict[str, Path]]:
    """Synthesise and certify both paper examples (vertex mode) and certify the published gains.

    Writes ``<out_dir>/<name>.json`` for each synthesised controller. With ``cache_dir`` the
    synthesis goes through :func:`lpvctrl.synth.cache.cached_synthesis` (a hit takes no solver time).
    Returns (printable table, {name: controller path}).
    """
    from lpvctrl.synth.cache import cached_synthesis

    rows, paths = [], {}
    for name in (n for n in EXAMPLES if not n.endswith("_physical")):  # the paper's examples
        t = time.perf_counter()
        path = Path(out_dir) / f"{name}.json"
        if cache_dir is not None:
            ctrl, _, hit = cached_synthesis(name, cache_dir, mode="vertex", solver=solver,
                                            certify_solver=certify_solver, progress=progress)
            ctrl.save(path)
            cert = ctrl.info["certificate"]
            cond = ctrl.info["conditioning"]
            rows.append((name, "synthesis (cached)" if hit else "synthesis (vertex)", ctrl.info["gamma_star"],
                         ctrl.gamma, cert["gamma_certified"], time.perf_counter() - t, cert["passed"],
                         cond.get("max_gain"), cond.get("cond_I_minus_XY")))
        else:
            res = synth_to_file(name, path, solver=solver, certify_solver=certify_solver, progress=progress)
            c = res.certificate
            rows.append((name, "synthesis (vertex)", res.gamma_star, res.controller.gamma, c.gamma_certified,
                         time.perf_counter() - t, c.passed, res.conditioning.get("max_gain"),
                         res.conditioning.get("cond_I_minus_XY")))
        paths[name] = path
        if published:
            t = time.perf_counter()
            c = certify_controller(published_controller(name), name, solver=certify_solver)
            rows.append((name, "published gains", None, None, c.gamma_certified, time.perf_counter() - t, c.passed,
                         published_controller(name).max_gain(), None))
    head = f"{'plant':9s} {'controller':19s} {'gamma*':>8s} {'claimed':>8s} {'certified':>9s} {'time s':>7s} " \
           f"{'certificate':>11s} {'max gain':>9s} {'cond(I-XY)':>10s}"
    f = lambda x, w, p=4: (f"{x:{w}.{p}f}" if x is not None else f"{'-':>{w}s}")  # noqa: E731
    lines = [head, "-" * len(head)]
    for nm, kind, gs, gc, gcert, dt, ok, mg, cn in rows:
        lines.append(f"{nm:9s} {kind:19s} {f(gs, 8)} {f(gc, 8)} {f(gcert, 9)} {dt:7.1f} "
                     f"{'PASSED' if ok else 'FAILED':>11s} {f(mg, 9, 1)} {f(cn, 10, 1)}")
    return "\n".join(lines), paths
