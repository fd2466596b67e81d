"""Rerun recordings of physics runs: the network recording's entity paths, one sample per control
period for every series, body transforms equal to MuJoCo's xpos/xquat, z against a second
computation, `rerun rrd verify`, and the --rerun flag of sim.closedloop."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import lpvctrl

RERUN = Path(sys.executable).parent / "rerun"


def rows_by_entity(path) -> Counter:
    import rerun.chunk as ch

    cnt = Counter()
    for c in ch.RrdReader(str(path)).stream():
        cnt[str(c.entity_path).lstrip("/")] += c.num_rows
    return cnt


def chunks(path, entity):
    import rerun.chunk as ch

    return [c for c in ch.RrdReader(str(path)).stream() if str(c.entity_path).lstrip("/") == entity]


@pytest.fixture(scope="module")
def vtol_run():
    from sim.closedloop import run_scenario

    traj = run_scenario("vtol", lpvctrl.published_controller("vtol"), 3, 1.5)
    return traj, traj.scene.model


def test_physics_recording_paths_and_counts(tmp_path, vtol_run):
    from lpvctrl.netsim.recording import write_recording
    from sim.recording import write_physics_recording

    traj, model = vtol_run
    T, N, n = traj.x.shape
    plant = lpvctrl.load_plant("vtol")
    path = write_physics_recording(traj, model, tmp_path / "phys.rrd", plant=plant)
    got = rows_by_entity(path)
    # the network twin's recording of a run of the same shape: its paths are all here
    net = SimpleNamespace(t=traj.t, x=traj.x, u=traj.u, rho=traj.rho, rho_common=traj.rho.mean(axis=1), sigma=traj.sigma,
                          tau=traj.tau, meta={"params": list(plant.params)})
    net_path = write_recording(net, tmp_path / "net.rrd", list(traj.patterns))
    net_paths = {p for p in rows_by_entity(net_path) if not p.startswith("__")}
    assert net_paths <= set(got), net_paths - set(got)
    for p in net_paths:  # and with the same number of samples
        if p != "graph/nodes":
            assert got[p] == rows_by_entity(net_path)[p], p
    for i in range(N):
        for j in range(n):
            assert got[f"agents/{i}/x/{j}"] == T
        for j in range(plant.nu):
            assert got[f"agents/{i}/u/{j}"] == T
        for j in range(plant.nz):
            assert got[f"agents/{i}/z/{j}"] == T
        for j in range(plant.nw):
            assert got[f"agents/{i}/w/{j}"] == T
        assert got[f"agents/{i}/rho/rho"] == T
    assert got["signals/sigma"] == T and got["signals/rho/rho"] == T
    assert got["graph/edges"] == 1 + np.count_nonzero(np.diff(traj.sigma))
    assert got["world/edges"] == T and got["states/points"] == T
    bodies = [model.body(b).name for b in range(1, model.nbody)]
    assert {f"agent{i}/airframe" for i in range(N)} <= set(bodies)
    for b in bodies:
        assert got[f"world/bodies/{b}"] == T + 1   # T transforms + one static point
    assert any(p.startswith("envelope/") for p in got)   # every physics run carries its envelope
    if RERUN.exists():
        r = subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, timeout=120)
        assert r.returncode == 0, r.stderr.decode()[-2000:]


def test_body_transforms_are_mujocos(vtol_run):
    import mujoco

    from sim.recording import body_poses

    traj, model = vtol_run
    names, pos, quat = body_poses(traj, model)
    data = mujoco.MjData(model)
    k = 97
    data.qpos[:] = traj.qpos[k]
    mujoco.mj_forward(model, data)
    assert np.allclose(pos[k], data.xpos[1:]) and np.allclose(quat[k], data.xquat[1:])
    i = names.index("agent1/airframe")
    assert np.allclose(pos[:, i], traj.positions[:, 1])   # the loop's own marker positions


def test_performance_output_against_a_loop(vtol_run):
    from sim.recording import _delayed, disturbance, performance_output

    traj, model = vtol_run
    plant = lpvctrl.load_plant("vtol")
    w, note = disturbance(traj, model, plant)
    assert note == "" and np.abs(w).max() > 0          # the gust, as the network twin sees it
    z = performance_output(traj, plant, w)
    xd = _delayed(traj)
    for k in (0, 60, 120):
        P = traj.patterns[traj.sigma[k]]
        for i in range(traj.n_agents):
            r = traj.rho[k, i]
            ref = np.zeros(plant.nz)
            for a, b, v in (("C_a11", "C_b11", traj.x), ("C_a12", "C_b12", xd), ("D_a11", "D_b11", w),
                            ("D_a12", "D_b12", traj.u)):
                ref += plant.part(a, r) @ v[k, i] + plant.part(b, r) @ sum(P[i, j] * v[k, j] for j in range(traj.n_agents))
            assert np.allclose(z[k, i], ref, rtol=1e-12, atol=1e-12)
    # the delayed state: at a sample time t - tau on the grid it is that sample
    assert np.allclose(xd[0], traj.x[0])


def test_envelope_series_are_recorded(tmp_path, vtol_run):
    from sim.recording import write_physics_recording

    traj, model = vtol_run
    T = traj.t.size
    inside = traj.t < 1.0
    traj2 = SimpleNamespace(**vars(traj))
    traj2.consensus_error = traj.consensus_error
    traj2.n_agents = traj.n_agents
    traj2.envelope_series = {"inside": inside, "violations": {"rate": ~inside}}
    got = rows_by_entity(write_physics_recording(traj2, model, tmp_path / "env.rrd"))
    assert got["envelope/inside"] == T and got["envelope/violations/rate"] == T
    tb = chunks(tmp_path / "env.rrd", "envelope/inside")[0].to_record_batch()
    col = [c for c in tb.schema.names if "scalars" in c.lower()][0]
    vals = np.concatenate([np.asarray(v) for v in tb.column(col).to_pylist()])
    assert np.array_equal(vals, inside.astype(float))


def test_closedloop_rerun_flag(tmp_path, capsys):
    from sim.closedloop import main

    rrd = tmp_path / "u.rrd"
    assert main(["unicycle", "--published", "--agents", "3", "--seconds", "0.3", "--rerun", str(rrd)]) == 0
    got = rows_by_entity(rrd)
    assert got["agents/2/x/0"] == 31 and got["agents/2/z/0"] == 31   # z does not depend on w here
    assert not any("/w/" in p for p in got)                          # no network twin: no w
    assert main(["unicycle", "--rerun", str(tmp_path / "u.txt")]) == 2
    assert ".rrd" in capsys.readouterr().err
