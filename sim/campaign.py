"""The physics engine of lpvctrl campaigns: ``engine = "python:sim.campaign:physics_task"``.

lpvctrl never imports sim; the campaign runner resolves this function by its dotted path at run
time (:func:`lpvctrl.campaign.tasks.resolve_engine`). :func:`physics_task` runs one robot
scenario of the registry (:func:`sim.closedloop.run_scenario`, MuJoCo in the loop with the
distributed controller, delay buffer and switching) and returns its consensus metrics; with
``save`` it writes the trajectory (``.npz``, deterministic bytes) and a video (``.mp4``).

A physics run measures consensus, not ||z||/||w||, so it claims no ratio against gamma: ``covered``
is 0 (the column the campaign report compares with gamma). Whether each run stayed inside what its
controller's certificate covers is ``envelope_inside``: the envelope monitor of every physics run
(``sim.envelope``; the trajectory's ``envelope_series["inside"]``, all periods), 1 only for a run
with a controller whose certificate covers the rigid body (the robots' physical controllers, e.g. a
controller_file from ``python -m sim.closedloop``'s cache) that stayed inside it; the paper's
published gains, certified for the LPV model only, leave it.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from typing import Any

import numpy as np

from lpvctrl.campaign.spec import Axis

__all__ = ["physics_task"]

AXES: dict[str, Axis] = {
    "robot": Axis("str", "unicycle", "robot of the sim registry (sim.robots)"),
    "controller_file": Axis("str", "spec", "'spec': the spec's controller; else a controller file for this robot"),
    "agents": Axis("int", 5, "number of agents N"),
    "seconds": Axis("float", 12.0, "simulated time, s"),
    "seed": Axis("int", 0, "seed of the switching draws and the scenario's random start"),
    "switch_period": Axis("float", 1.0, "switching resampling period, s"),
    "push_force": Axis("float", 60.0, "lateral push on one agent, N (unicycle-type robots)"),
    "push_start": Axis("float", 4.0, "push start, s"),
    "push_duration": Axis("float", 0.3, "push length, s"),
    "push_agent": Axis("int", 0, "pushed agent"),
    "mode": Axis("str", "physical", "rho1 measured ('physical') or the paper's 5 sin t ('exogenous')",
                 ("physical", "exogenous")),
    "omega_rate_limit": Axis("float?", "none", "rate limit on the commanded yaw rate, rad/s^2 ('none': monitored only)"),
}

METRICS = {
    "consensus_initial": "consensus error at t = 0",
    "consensus_peak": "peak consensus error after the disturbance starts",
    "consensus_final": "consensus error at the end",
    "disagreement_final": "disagreement at the end",
    "settling_time": "from the peak to the last time e > final + 5 % (peak - final), s",
    "switches": "topology switches applied",
    "rho_max_abs_rate": "largest measured |rho'| (against the design rate bound)",
    "rho_fraction_over_rate": "fraction of control ticks with |rho'| over the rate bound",
    "rho_in_bounds": "1 if the measured rho stayed in the box and rate bound, else 0",
    "covered": "0: a physics run claims no ||z||/||w|| against gamma (it measures consensus)",
    "envelope_inside": "1/0: the run stayed inside its certificate's envelope at every control period (sim.envelope; "
                       "nan if the trajectory carries no envelope series)",
}

def _save_npz(traj, path: str, scenario: dict) -> None:
    arrays = {"t": traj.t, "x": traj.x, "u": traj.u, "rho": traj.rho, "sigma": traj.sigma, "tau": traj.tau,
              "qpos": traj.qpos, "positions": traj.positions, "patterns": traj.patterns,
              "meta": np.array(json.dumps({"robot": traj.robot.name, "scenario": scenario, "control_dt": traj.control_dt,
                                           "physics_dt": traj.physics_dt, "events": traj.events}, default=str))}
    from lpvctrl.atomic import atomic_output

    with atomic_output(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as zf:
        for name, arr in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asanyarray(arr), allow_pickle=False)
            zf.writestr(zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0)), buf.getvalue())


def physics_task(scenario: dict[str, Any], context: dict[str, Any], save: str | None = None) -> dict[str, float]:
    """One MuJoCo closed-loop run of ``scenario``; context {"plant", "controller"} from the spec."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")  # a worker renders only for a replay with save
    from .closedloop import load_controller_for, run_scenario, summarize
    from .robots import get

    sc = scenario
    robot = get(sc["robot"])
    cfile = sc["controller_file"]
    ref = context.get("controller", "published") if cfile == "spec" else cfile
    ctrl, plant = load_controller_for(robot, None if ref == "published" else ref)
    kw = {k: sc[k] for k in robot.scenario_axes if k in sc}  # what the robot's scenario takes
    if "push_force" in kw:
        kw["push_force"] = (0.0, float(sc["push_force"]))
    if "omega_rate_limit" in kw:
        kw["omega_rate_limit"] = None if sc["omega_rate_limit"] == "none" else float(sc["omega_rate_limit"])
    traj = run_scenario(robot, ctrl, n_agents=int(sc["agents"]), seconds=float(sc["seconds"]),
                        rng=int(sc["seed"]), plant=plant, switch_period=float(sc["switch_period"]), **kw)
    s = summarize(traj)
    mon = s.get("scheduling_monitor") or {}
    series = traj.envelope_series or {}
    inside = series.get("inside") if isinstance(series, dict) else None
    env = float(bool(np.all(np.asarray(inside, bool)))) if inside is not None else math.nan
    if save is not None:
        _save_npz(traj, str(save) + ".npz", {k: sc[k] for k in sorted(sc)})
        from .render import render_trajectory

        render_trajectory(traj, traj.scene.model, str(save) + ".mp4", progress=False)
    return {"consensus_initial": s["initial"], "consensus_peak": s["peak_after_disturbance"],
            "consensus_final": s["final"], "disagreement_final": s["final_disagreement"],
            "settling_time": s["settling_time_5pct"], "switches": float(s["switches"]),
            "rho_max_abs_rate": float(mon.get("max_abs_rate", math.nan)),
            "rho_fraction_over_rate": float(mon.get("fraction_over_rate", math.nan)),
            "rho_in_bounds": float(bool(mon.get("ok"))) if mon else math.nan, "covered": 0.0,
            "envelope_inside": env}


def _check(spec) -> None:
    """At spec load: every agents and seconds value the sweep takes within the physics run's
    bounds (sim._cli.check_physics_run), so that a huge scenario is refused before any runs."""
    from lpvctrl.campaign.runner import axis_values

    from ._cli import check_physics_run

    num = lambda vals: [v for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)]  # noqa: E731
    agents = num(axis_values(spec, "agents")) or [AXES["agents"].default]
    seconds = num(axis_values(spec, "seconds")) or [AXES["seconds"].default]
    try:
        for n in (min(agents), max(agents)):
            check_physics_run(int(n), float(max(seconds)))
    except ValueError as exc:
        raise ValueError(f"spec {spec.source}: {str(exc).replace('--agents', 'agents').replace('--seconds', 'seconds')}") from None


def physics_check(spec) -> None:
    """Before any store exists: the sizes within the physics run's bounds (:func:`_check`), and
    every robot of the spec exists and accepts every controller it is given (by content:
    :func:`sim.closedloop.load_controller_for`)."""
    from lpvctrl.campaign.tasks import _axis_values

    _check(spec)

    from .closedloop import load_controller_for

    where = f"spec {spec.source}"
    for robot in _axis_values(spec, "robot"):
        for cfile in _axis_values(spec, "controller_file"):
            ref = spec.resolve(spec.controller) if cfile == "spec" else spec.resolve(cfile)
            try:
                load_controller_for(robot, None if ref == "published" else ref)
            except ValueError as exc:
                raise ValueError(f"{where}: robot {robot!r}: {exc}") from None


physics_task.check = physics_check
physics_task.AXES = AXES
physics_task.METRICS = METRICS
