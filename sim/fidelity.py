"""Fidelity of the LPV models against the MuJoCo rigid bodies (MATH §7.1, §7.2).

``python -m sim.fidelity ROBOT --out FILE.json [--plot renders/fidelity_ROBOT.png] [--quick]``

Each registered robot (:mod:`sim.robots`) provides its rig and report (``Robot.fidelity_report``):
(a) linearisation: the MuJoCo model linearised at the operating point on a grid of rho,
    converted to continuous time, against the LPV A(rho), B(rho) as relative errors;
(b) trajectories: one input sequence of growing amplitude through MuJoCo and through the LPV
    model; the relative error against amplitude shows where the linear model stops being
    faithful;
(c) the model-error gain (``model_error``, where the robot measures it: :func:`model_error_gain`):
    the largest one-period departure of the rigid body from the physical plant's LPV model over
    samples of a declared state region, as a gain, the size of the certificate's model-error
    channel (``[design].model_error`` of the plant file, MATH §9.3).
This module holds the generic pieces (finite differences, zero-order-hold integrals, the input
sequence, error norms), the report wrapper, the plot and the CLI.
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

import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

import lpvctrl  # noqa: E402

from ._cli import check_finite_args, check_output, entry_point  # noqa: E402

__all__ = ["central_jacobian", "model_error_gain", "lpv_period_step", "report", "plot", "main"]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """Relative error ||a - b||_F / ||b||_F."""
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def _max_entry_rel(a: np.ndarray, b: np.ndarray) -> float:
    """max_ij |a_ij - b_ij| / max(|b_ij|, 1e-3 max|b|): entry-wise, small entries floored."""
    floor = 1e-3 * float(np.max(np.abs(b)))
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), floor)))


def central_jacobian(f, x0: np.ndarray, eps: float) -> np.ndarray:
    """d f / d x at x0 by central differences: f (n,) -> (m,), returns (m, n)."""
    cols = []
    for k in range(x0.size):
        d = np.zeros_like(x0, dtype=float)
        d[k] = eps
        cols.append((f(x0 + d) - f(x0 - d)) / (2 * eps))
    return np.stack(cols, axis=1)


def _zoh_integral(A: np.ndarray, h: float) -> np.ndarray:
    """int_0^h expm(A s) ds, via the augmented matrix exponential."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A * h
    M[:n, n:] = np.eye(n) * h
    return scipy.linalg.expm(M)[:n, n:]


def _input_sequence(t: np.ndarray, nu: int) -> np.ndarray:
    """A fixed, smooth, multi-sine input shape (T, nu) with peak 1 per channel."""
    base = np.stack([np.sin(0.9 * t + 0.5 * k) + 0.5 * np.sin(2.3 * t + k) for k in range(nu)], axis=1)
    return base / np.max(np.abs(base), axis=0, keepdims=True)


def _lpv_zoh_sim(A: np.ndarray, B: np.ndarray, u: np.ndarray, h: float, x0=None) -> np.ndarray:
    """x' = A x + B u with u (T, nu) held over each step h: x (T + 1, n)."""
    n = A.shape[0]
    Ad = scipy.linalg.expm(A * h)
    Bd = _zoh_integral(A, h) @ B
    x = np.zeros((u.shape[0] + 1, n))
    if x0 is not None:
        x[0] = x0
    for k in range(u.shape[0]):
        x[k + 1] = Ad @ x[k] + Bd @ u[k]
    return x


def lpv_period_step(plant, rho, x, u, h: float, lam: float = 0.0) -> np.ndarray:
    """The LPV plant's state after h s from x (n,) with u (nu,) held, w = 0, frozen rho, no
    neighbour term (lam = 0; exact: one matrix exponential)."""
    md = plant.modal(np.asarray(rho, float), lam)
    A, B = md["A1"], md["B2"]
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * h, B * h
    E = scipy.linalg.expm(M)
    return E[:n, :n] @ np.asarray(x, float) + E[:n, n:] @ np.asarray(u, float)


def model_error_gain(samples, h: float) -> dict:
    """The model-error gain of a rig from one-period samples.

    samples: iterable of (x, u, x_rig, x_lpv, hidden): the LPV state x (n,) and input u (nu,) at
    the start of a control period of h s, the rig's state after it (the rigid body started in a
    state that reads x, u held by the robot's actuation) and the LPV plant's (u held, w = 0,
    :func:`lpv_period_step`); ``hidden`` (dict) the rigid-body state the LPV state does not fix.
    Samples with x = 0 and u = 0 (only the hidden state varied) give the residual

        beta = max |x_rig - x_lpv| / h                        (state units per second)

    and the others the gain

        eps = max (|x_rig - x_lpv| - beta h)+ / (h |(x, u)|)   (1/s),

    so that |x_rig - x_lpv| <= h (eps |(x, u)| + beta) on every sample: per unit time the rig
    departs from the model by at most eps |(x, u)| + beta, the size of a channel
    |p_i| <= eps |(x_i, u_i)| (``[design].model_error``, on the state) and an additive residual.
    It is a measurement over the samples, not a bound proven over the region."""
    rest, moved = [], []
    for x, u, xr, xl, hid in samples:
        q = np.concatenate([np.ravel(x), np.ravel(u)])
        err = float(np.linalg.norm(np.ravel(xr) - np.ravel(xl)))
        (moved if np.linalg.norm(q) > 0 else rest).append((q, err, np.ravel(xr) - np.ravel(xl), hid))
    if not moved:
        raise ValueError("samples: expected at least one sample with (x, u) != 0")
    beta = max((e for _, e, _, _ in rest), default=0.0) / h
    ratios = [max(e - beta * h, 0.0) / (h * float(np.linalg.norm(q))) for q, e, _, _ in moved]
    k = int(np.argmax(ratios))
    q, e, d, hid = moved[k]
    per_row = np.max(np.abs(np.array([dd for _, _, dd, _ in moved + rest])), axis=0) / h
    rest_row = (np.max(np.abs(np.array([dd for _, _, dd, _ in rest])), axis=0) / h if rest
                else np.zeros_like(per_row))
    return {"gain": float(ratios[k]), "residual": float(beta), "samples": len(moved), "rest_samples": len(rest),
            "period_s": float(h), "largest_rate_error_per_row": per_row.tolist(),
            "residual_per_row": rest_row.tolist(),
            "worst": {"x_u": q.tolist(), "error": d.tolist(), "hidden": hid}}


def report(robot, quick: bool = False) -> dict:
    """The full fidelity report of ``robot`` (a registered name) as a JSON-able dict."""
    import mujoco

    from .robots import get

    r = get(robot)
    rep = r.fidelity_report(lpvctrl.load_plant(r.plant), quick=quick)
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
    check_output(args.out, ".json")
    if args.plot:
        check_output(args.plot, ".png", "--plot")
    rep, out, png = run(args.robot, args.out, args.plot, quick=args.quick)
    s = rep["summary"]
    print(f"{args.robot}: " + ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}"
                                         for k, v in s.items()))
    print(f"wrote {out} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
