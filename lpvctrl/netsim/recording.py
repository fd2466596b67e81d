"""rerun-sdk recordings of network runs (``--rerun FILE.rrd``), written to a file, no viewer.

Entities (timeline ``time``, seconds):

* ``graph/nodes`` — the agents as points on a fixed circle layout, labelled; ``graph/edges`` —
  the current topology's edges (pairs with P^sigma_ij != 0), logged at every switch;
* ``states/points`` — every agent's (x_1, x_2) as a 2-D point (plant state, first two components);
* ``signals/sigma``, ``signals/tau``, ``signals/rho/<name>`` — scalar series;
* ``agents/<i>/x/<j>``, ``agents/<i>/u/<j>`` — scalar series per agent, for the first
  ``max_series_agents`` agents (default 20; large networks would otherwise swamp the viewer).

Open with ``rerun FILE.rrd``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lpvctrl.atomic import atomic_output

__all__ = ["write_recording"]


def _edges(P) -> np.ndarray:
    """Undirected edges (E, 2) with i < j of a sparse or dense pattern."""
    import scipy.sparse as sp

    C = sp.coo_array(P)
    m = (C.row < C.col) & (C.data != 0)
    return np.stack([C.row[m], C.col[m]], axis=1)


def write_recording(result, path: str | Path, patterns, *, param_names=None,
                    max_series_agents: int = 20, max_frames: int = 2000) -> Path:
    """Write ``result`` (:class:`lpvctrl.netsim.SimResult`) as a rerun recording at ``path``.

    patterns: the run's topology family (list of m (N, N) arrays/sparse matrices) for the edges.
    max_frames: at most this many samples are logged as 2-D frames (evenly thinned). A result
    whose meta holds its ``certificate_coverage`` (:func:`lpvctrl.netsim.network.run_to_file`) gets
    it as the text document ``certificate``: what the certificate covers and whether the run stayed inside.
    The file is written to a temporary name first and renamed when complete.
    """
    import rerun as rr

    path = Path(path)
    if path.suffix != ".rrd":
        raise ValueError(f"rerun: expected a .rrd file name, given {str(path)!r}")
    t = np.asarray(result.t, float)
    T, N, n = result.x.shape
    names = list(param_names or result.meta.get("params") or [f"rho{j + 1}" for j in range(np.asarray(result.rho_common).shape[1])])
    rec = rr.RecordingStream("lpvctrl_netsim", recording_id="lpvctrl-netsim")
    with atomic_output(path) as tmp:
        rec.save(str(tmp))
        times = [rr.TimeColumn("time", duration=t)]
        rec.send_columns("signals/sigma", indexes=times, columns=rr.Scalars.columns(scalars=result.sigma.astype(float)))
        rec.send_columns("signals/tau", indexes=times, columns=rr.Scalars.columns(scalars=result.tau))
        for j, nm in enumerate(names):
            rec.send_columns(f"signals/rho/{nm}", indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(result.rho_common)[:, j]))
        for i in range(min(N, max_series_agents)):
            for j in range(n):
                rec.send_columns(f"agents/{i}/x/{j}", indexes=times, columns=rr.Scalars.columns(scalars=result.x[:, i, j]))
            for j in range(result.u.shape[2]):
                rec.send_columns(f"agents/{i}/u/{j}", indexes=times, columns=rr.Scalars.columns(scalars=result.u[:, i, j]))
        # graph: fixed circle layout, edges at every switch
        ang = 2 * np.pi * np.arange(N) / N
        layout = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        rec.set_time("time", duration=float(t[0]))
        rec.log("graph/nodes", rr.Points2D(layout, labels=[f"agent {i}" for i in range(N)] if N <= 50 else None,
                                           radii=0.03), static=True)
        edges_by_sigma = {}
        prev = None
        for k in range(T):
            s = int(result.sigma[k])
            if s != prev:
                if s not in edges_by_sigma:
                    e = _edges(patterns[s])
                    edges_by_sigma[s] = [layout[[a, b]] for a, b in e]
                rec.set_time("time", duration=float(t[k]))
                rec.log("graph/edges", rr.LineStrips2D(edges_by_sigma[s], radii=0.005))
                prev = s
        frames = np.unique(np.linspace(0, T - 1, min(T, max_frames)).round().astype(int))
        pts = result.x[:, :, :2] if n >= 2 else np.concatenate([result.x[:, :, :1], np.zeros((T, N, 1))], axis=2)
        for k in frames:
            rec.set_time("time", duration=float(t[k]))
            rec.log("states/points", rr.Points2D(pts[k], radii=0.02))
        cv = result.meta.get("certificate_coverage")
        if cv:  # the run against its controller's certificate (lpvctrl.netsim.coverage), as the CLI prints it
            from lpvctrl.netsim.coverage import coverage_lines

            rec.log("certificate", rr.TextDocument("\n".join(coverage_lines(cv))), static=True)
        rec.flush()
        rec.disconnect()
    return path
