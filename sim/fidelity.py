"""Fidelity of the LPV models against the MuJoCo rigid bodies (MATH §7.1, §7.2).

``python -m sim.fidelity ROBOT --out FILE.json [--plot renders/fidelity_ROBOT.png] [--quick]``

Each registered robot (:mod:`sim.robots`) provides its rig and report (``Robot.fidelity_report``):
(a) linearisation: the MuJoCo model linearised at the operating point on a grid of rho,
    converted to continuous time, against the LPV A(rho), B(rho) as relative errors;
(b) trajectories: one input sequence of growing amplitude through MuJoCo and through the LPV
    model; the relative error against amplitude shows where the linear model stops being
    faithful;
(c) the model-error gain (``model_error``, where the robot measures it:
    :func:`sim.lpvfit.model_error_gain`): the largest one-period departure of the rigid body from
    the physical plant's LPV model over samples of a declared state region, as a gain, the size of
    the certificate's model-error channel (``[design].model_error`` of the plant file, MATH §9.3).
The generic pieces (finite differences, zero-order-hold integrals, the input sequence, error
norms, the model-error gain) are the engine floor's :mod:`sim.lpvfit`; this module is the entry
point: the report wrapper, the plot and the CLI.
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # entry point: choose the GL backend before MuJoCo loads
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sim._cli import require_gl

    require_gl("python -m sim.fidelity")  # an unavailable backend: one line and exit 2, not a traceback

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402


import lpvctrl  # noqa: E402

from ._cli import check_finite_args, check_output, entry_point  # noqa: E402
from .lpvfit import central_jacobian, lpv_period_step, model_error_gain  # noqa: E402,F401 - kept importable from here

__all__ = ["central_jacobian", "model_error_gain", "lpv_period_step", "report", "plot", "main"]


def report(robot, quick: bool = False) -> dict:
    """The full fidelity report of ``robot`` (a registered name) as a JSON-able dict."""
    import mujoco

    from .robots import get

    r = get(robot)
    rep = r.fidelity_report(r.plants()["paper"], quick=quick)
    if "model_error" not in rep:
        from .model_error import REPORTS

        if r.name in REPORTS:
            rep = dict(rep, model_error=REPORTS[r.name](quick=quick))
            rep["summary"] = dict(rep["summary"], model_error_gain=rep["model_error"]["gain"],
                                  model_error_residual=rep["model_error"]["residual"])
    return {"robot": r.name, "linearisation": rep["linearisation"], "trajectory": rep["trajectory"],
            "summary": rep["summary"], **{k: v for k, v in rep.items()
                                          if k not in ("linearisation", "trajectory", "summary")},
            "mujoco": mujoco.__version__}


def plot(rep: dict, path: str | Path) -> Path:
    """Two panels: (a) linearisation error over rho, (b) trajectory error over input amplitude
    (each drawn by the robot's ``fidelity_plot``)."""
    from matplotlib.figure import Figure

    from .robots import get

    path = Path(path)
    fig = Figure(figsize=(10, 4))
    ax1, ax2 = fig.subplots(1, 2)
    get(rep["robot"]).fidelity_plot(rep, ax1, ax2)
    ax1.set_ylabel("relative error vs LPV")
    ax1.set_title("(a) MuJoCo linearisation vs A(rho), B(rho)")
    ax1.legend(fontsize=7)
    ax2.set_ylabel("max |x_mj - x_lpv| / max |x_lpv|")
    ax2.set_title("(b) same input through both")
    ax2.legend(fontsize=7)
    fig.suptitle(f"LPV fidelity: {rep['robot']}")
    fig.tight_layout()
    return lpvctrl.save_figure(fig, path)


def run(robot, out, plot_path=None, quick: bool = False) -> tuple[dict, Path, Path]:
    """Report, JSON at ``out`` and plot at ``plot_path`` (default renders/fidelity_ROBOT.png)."""
    rep = report(robot, quick=quick)
    js = lpvctrl.write_json_atomic(rep, out)
    png = plot(rep, plot_path or Path("renders") / f"fidelity_{rep['robot']}.png")
    return rep, Path(js), png


@entry_point("sim.fidelity")
def main(argv=None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from .robots import names

    ap = argparse.ArgumentParser(prog="python -m sim.fidelity", description=__doc__.splitlines()[0])
    ap.add_argument("robot", choices=names(), help="a registered robot (e.g. unicycle)")
    ap.add_argument("--out", required=True, help="JSON report path")
    ap.add_argument("--plot", default=None, help="PNG path (default renders/fidelity_ROBOT.png)")
    ap.add_argument("--quick", action="store_true", help="coarse grid, short horizon")
    args = ap.parse_args(argv)
    check_finite_args(args)
    from lpvctrl.app.flags import check_outputs

    check_outputs(args, {"out": ".json", "plot": ".png"})
    rep, out, png = run(args.robot, args.out, args.plot, quick=args.quick)
    s = rep["summary"]
    print(f"{args.robot}: " + ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}"
                                         for k, v in s.items()))
    print(f"wrote {out} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
