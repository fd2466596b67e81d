"""rerun-sdk recordings of physics runs (``--rerun FILE.rrd`` of ``sim.closedloop`` and ``sim.render``).

The entity paths are those of the network recordings (:mod:`lpvctrl.netsim.recording`), so a
physics run and its network twin open side by side (timeline ``time``, seconds):

* ``graph/nodes``, ``graph/edges`` — the agents on the same fixed circle layout, the current
  topology's edges logged at every switch; ``states/points`` — every agent's (x_1, x_2);
* ``signals/sigma``, ``signals/tau``, ``signals/rho/<name>`` — scalars; for the physics
  ``signals/rho/<name>`` is the formation mean of the measured rho_i (the network twin's one
  shared schedule);
* ``agents/<i>/x/<j>``, ``agents/<i>/u/<j>`` — per-agent LPV state and input;

and, for the physics only:

* ``agents/<i>/rho/<name>``, ``agents/<i>/z/<j>``, ``agents/<i>/w/<j>`` — per-agent measured
  scheduling parameter, performance output z and disturbance w (both in the LPV model's units:
  w as the robot's network twin maps it, ``Robot.network_inputs``; z from the plant's C1, D11, D12
  parts, with the delayed plant state interpolated from the run; when the robot gives no network
  twin for the run, w is left out, and z too unless it does not depend on w; ``notes`` says so);
* ``world/bodies/<body>`` — every MuJoCo body's 3D transform (xpos, xquat) per sample, with a
  point at its origin; ``world/edges`` — the current graph's edges between the agents in 3D;
* ``envelope/inside`` (1 inside, 0 outside) and ``envelope/violations/<bound>`` (1 where that
  bound is violated) when the trajectory carries an envelope (``traj.envelope_series``).

Open with ``rerun FILE.rrd``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["performance_output", "disturbance", "body_poses", "write_physics_recording"]


def disturbance(traj, model, plant) -> tuple[np.ndarray | None, str]:
    """(w (T, N, nw), "") of the run from the robot's network twin (``Robot.network_inputs``;
    w = 0 where the twin has no disturbance), or (None, reason) when the robot gives no twin
    for this run (e.g. the unicycle's physical-rho mode)."""
    T, N = traj.t.size, traj.n_agents
    try:
        _, w_fn = traj.robot.network_inputs(traj, model, plant)
    except (NotImplementedError, ValueError) as exc:
        return None, f"w not recorded: {exc}"
    w = np.zeros((T, N, plant.nw))
    if w_fn is not None:
        for k, t in enumerate(traj.t):
            w[k] = w_fn(float(t))
    return w, ""


def _delayed(traj) -> np.ndarray:
    """x(t - tau(t)) (T, N, n), linear interpolation on the control grid, x(0) before 0."""
    t = traj.t
    td = np.clip(t - traj.tau, 0.0, t[-1])
    f = td / traj.control_dt
    i0 = np.clip(np.floor(f).astype(int), 0, t.size - 1)
    i1 = np.minimum(i0 + 1, t.size - 1)
    a = (f - i0)[:, None, None]
    return (1 - a) * traj.x[i0] + a * traj.x[i1]


def performance_output(traj, plant, w) -> np.ndarray:
    """z (T, N, nz) = C1 x_i + C12 x_i(t - tau) + D11 w_i + D12 u_i + sum_j P^sigma_ij (the b parts
    of the same terms), the plant's performance output along the run; rho per agent."""
    x, u = traj.x, traj.u
    xd = _delayed(traj)
    T, N, _ = x.shape
    S = plant.s
    rho = np.asarray(traj.rho, dtype=float)                        # (T, N, s)
    Pk = np.asarray(traj.patterns, dtype=float)[traj.sigma]        # (T, N, N)

    def coeffs(key):  # every part is affine in rho: G(rho) = G0 + sum_j rho_j G_j
        G0 = plant.part(key, np.zeros(S))
        Gj = np.stack([plant.part(key, np.eye(S)[j]) - G0 for j in range(S)])
        return G0, Gj

    def apply(key, v):  # G(rho_i) v_i, (T, N, nz)
        G0, Gj = coeffs(key)
        return np.einsum("zq,tnq->tnz", G0, v) + np.einsum("tns,szq,tnq->tnz", rho, Gj, v)

    z = np.zeros((T, N, plant.nz))
    for ka, kb, v in (("C_a11", "C_b11", x), ("C_a12", "C_b12", xd), ("D_a11", "D_b11", w),
                      ("D_a12", "D_b12", u)):
        z += apply(ka, v)
        z += apply(kb, np.einsum("tij,tjq->tiq", Pk, v))
    return z


def body_poses(traj, model) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(names, xpos (T, B, 3), xquat (T, B, 4) wxyz) of every body but the world, from qpos."""
    import mujoco

    data = mujoco.MjData(model)
    B = model.nbody - 1
    names = [model.body(b).name or f"body{b}" for b in range(1, model.nbody)]
    pos = np.zeros((traj.t.size, B, 3))
    quat = np.zeros((traj.t.size, B, 4))
    for k in range(traj.t.size):
        data.qpos[:] = traj.qpos[k]
        mujoco.mj_kinematics(model, data)
        pos[k] = data.xpos[1:]
        quat[k] = data.xquat[1:]
    return names, pos, quat


def _edges(P) -> np.ndarray:
    P = np.asarray(P)
    i, j = np.nonzero(np.triu(P, 1))
    return np.stack([i, j], axis=1)


def _violations(series, T: int) -> dict[str, np.ndarray]:
    """bound name -> (T,) float (1 violated) from envelope_series['violations'] in any of the
    forms :func:`sim.panel.violation_names` reads."""
    from .panel import violation_names

    v = (series or {}).get("violations")
    if v is None:
        return {}
    if isinstance(v, dict):
        out = {}
        for name, arr in v.items():
            a = np.asarray(arr, dtype=bool)
            out[str(name)] = a.reshape(T, -1).any(axis=1).astype(float)
        return out
    names = sorted({n for k in range(T) for n in violation_names(series, k)})
    return {n: np.array([float(n in violation_names(series, k)) for k in range(T)]) for n in names}


def write_physics_recording(traj, model, path: str | Path, plant=None, *, max_series_agents: int = 20,
                            max_frames: int = 2000) -> Path:
    """Write the physics run ``traj`` (on ``model``) as a rerun recording at ``path`` (.rrd).

    plant: the LPV plant (default: the robot's); per-agent series for the first
    ``max_series_agents`` agents; at most ``max_frames`` samples (evenly thinned) of the 3D and
    2-D points and edges. Written to a temporary name and renamed when complete.
    """
    import rerun as rr

    import lpvctrl
    from lpvctrl.atomic import atomic_output

    path = Path(path)
    if path.suffix != ".rrd":
        raise ValueError(f"--rerun: expected a .rrd file name, got {str(path)!r}")
    plant = traj.robot.plants()["paper"] if plant is None else plant
    t = np.asarray(traj.t, float)
    T, N, n = traj.x.shape
    names = list(plant.params)
    w, w_note = disturbance(traj, model, plant)
    z, z_note = None, ""
    if w is not None:
        z = performance_output(traj, plant, w)
    elif all(not np.any(plant.part(k, np.zeros(plant.s))) and not np.any(plant.part(k, np.ones(plant.s)))
             for k in ("D_a11", "D_b11")):  # z does not depend on w: exact with w = 0
        z = performance_output(traj, plant, np.zeros((T, N, plant.nw)))
    else:
        z_note = "z not recorded: it depends on w (D11 != 0), which is not known for this run"
    bnames, bpos, bquat = body_poses(traj, model)
    series = getattr(traj, "envelope_series", None) or None
    rec = rr.RecordingStream("lpvctrl_physics", recording_id=f"lpvctrl-physics-{traj.robot.name}")
    with atomic_output(path) as tmp:
        rec.save(str(tmp))
        times = [rr.TimeColumn("time", duration=t)]

        def scalars(entity, values):
            rec.send_columns(entity, indexes=times, columns=rr.Scalars.columns(scalars=np.asarray(values, float)))

        scalars("signals/sigma", traj.sigma.astype(float))
        scalars("signals/tau", traj.tau)
        for j, nm in enumerate(names):
            scalars(f"signals/rho/{nm}", traj.rho[:, :, j].mean(axis=1))
        scalars("signals/consensus_error", traj.consensus_error())
        for i in range(min(N, max_series_agents)):
            for j in range(n):
                scalars(f"agents/{i}/x/{j}", traj.x[:, i, j])
            for j in range(traj.u.shape[2]):
                scalars(f"agents/{i}/u/{j}", traj.u[:, i, j])
            for j, nm in enumerate(names):
                scalars(f"agents/{i}/rho/{nm}", traj.rho[:, i, j])
            for j in range(z.shape[2] if z is not None else 0):
                scalars(f"agents/{i}/z/{j}", z[:, i, j])
            for j in range(w.shape[2] if w is not None else 0):
                scalars(f"agents/{i}/w/{j}", w[:, i, j])
        notes = [f"physics run of {traj.robot.name}, {N} agents, {t[-1]:g} s; entity paths as lpvctrl.netsim.recording"]
        notes += [n for n in (w_note, z_note) if n]
        rec.log("notes", rr.TextDocument("\n\n".join(notes)), static=True)
        if series is not None and series.get("inside") is not None:
            scalars("envelope/inside", np.asarray(series["inside"], dtype=bool).reshape(T).astype(float))
            for nm, v in _violations(series, T).items():
                scalars(f"envelope/violations/{nm}", v)
        # bodies: one transform per sample, a labelled point at the origin (static)
        for b, nm in enumerate(bnames):
            ent = f"world/bodies/{nm}"
            rec.send_columns(ent, indexes=times, columns=rr.Transform3D.columns(
                translation=bpos[:, b], quaternion=bquat[:, b][:, [1, 2, 3, 0]]))
            rec.log(ent, rr.Points3D([[0.0, 0.0, 0.0]], radii=0.05, labels=[nm]), static=True)
        # graph (the network recording's layout), 3D edges and 2-D state points
        ang = 2 * np.pi * np.arange(N) / N
        layout = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        rec.set_time("time", duration=float(t[0]))
        rec.log("graph/nodes", rr.Points2D(layout, labels=[f"agent {i}" for i in range(N)] if N <= 50 else None,
                                           radii=0.03), static=True)
        edges = {s: _edges(traj.patterns[s]) for s in np.unique(traj.sigma)}
        prev = None
        for k in range(T):
            s = int(traj.sigma[k])
            if s != prev:
                rec.set_time("time", duration=float(t[k]))
                rec.log("graph/edges", rr.LineStrips2D([layout[[a, b]] for a, b in edges[s]], radii=0.005))
                prev = s
        frames = np.unique(np.linspace(0, T - 1, min(T, max_frames)).round().astype(int))
        pts = traj.x[:, :, :2] if n >= 2 else np.concatenate([traj.x[:, :, :1], np.zeros((T, N, 1))], axis=2)
        for k in frames:
            rec.set_time("time", duration=float(t[k]))
            rec.log("states/points", rr.Points2D(pts[k], radii=0.02))
            p = traj.positions[k]
            e = edges[int(traj.sigma[k])]
            rec.log("world/edges", rr.LineStrips3D([p[[a, b]] for a, b in e], radii=0.05))
        rec.flush()
        rec.disconnect()
    return path
