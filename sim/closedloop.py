"""Physics closed loop of a registered robot: its scenario, its controller, the loop, the summary.

The entry point on top of the engine floor: :mod:`sim.loop` is the loop itself (the
:class:`~sim.loop.PhysicsLoop`, :func:`~sim.loop.simulate`, the :class:`~sim.loop.Trajectory`;
re-exported here under their old names); this module resolves a robot (:mod:`sim.robots`),
builds its scenario (``Robot.scenario``), picks and checks its controller
(:func:`load_controller_for`, :func:`physical_controller`), runs it (:func:`run_scenario`) and
summarises the run (:func:`summarize`, :func:`run_label`).

``python -m sim.closedloop ROBOT [--controller FILE.json | --published] [--agents N]
[--seconds T] [--exchange-period H] [--packet-loss P --max-losses K] [--jitter J]
[--push FORCE_N | --gust SPEED] [--out FILE.json] [--rerun FILE.rrd]`` prints and writes the
summary (and a rerun recording of the run, :mod:`sim.recording`); without ``--controller`` it
runs the robot's physical, certified controller (``Robot.physical_plant``, synthesised through
the one cache).
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # entry point: choose the GL backend before MuJoCo loads
    os.environ.setdefault("MUJOCO_GL", "egl")
    from sim._cli import require_gl

    require_gl("python -m sim.closedloop")  # an unavailable backend: one line and exit 2, not a traceback

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import lpvctrl  # noqa: E402
from lpvctrl.console import fmt  # noqa: E402

from ._cli import check_finite_args, check_output, check_physics_run, entry_point  # noqa: E402
from .loop import (  # noqa: E402,F401 - the loop's names, re-exported where they were
    Agents, PhysicsLoop, SchedulingMonitor, Signals, Tick, Trajectory, consensus_summary, control_substeps,
    default_switching, pattern_family, simulate)

__all__ = [
    "control_substeps", "pattern_family", "default_switching", "SchedulingMonitor", "Trajectory",
    "Agents", "Signals", "Tick", "PhysicsLoop", "simulate", "run_scenario", "consensus_summary", "load_controller_for",
    "physical_controller", "run_label", "uncovered_actuation", "main",
]


_SIM_KEYS = ("control_dt", "switch_period", "progress", "patterns", "switching", "exchange", "coverage")


def run_scenario(robot, controller, n_agents: int | None = None, seconds: float | None = None,
                 rng=0, plant=None, **kw) -> Trajectory:
    """Robot ``robot``'s scenario (``Robot.scenario``) with N agents for ``seconds`` (defaults:
    the robot's). Keywords of :func:`simulate` go there, the rest to the scenario. With the
    robot's physical plant (by content: :meth:`sim.robots.Robot.plant_role`) and no ``exchange``
    given, the exchange is :func:`sim.exchange.default_exchange` (the one its certificate's tau_bar
    is sized for), and without ``switch_period`` the plant file's ``[schedule] switch_period``."""
    from .robots import get

    r = get(robot)
    check_physics_run(n_agents, seconds)
    plant = r.plants()["paper"] if plant is None else plant
    sim_kw = {k: kw.pop(k) for k in _SIM_KEYS if k in kw}
    physical = r.plant_role(plant) == "physical"
    if "switch_period" not in sim_kw and physical and plant.schedule is not None:
        sim_kw["switch_period"] = plant.schedule.switch_period  # the plant file's [schedule]
    if "exchange" not in sim_kw and physical:
        # the physical plant's tau_bar is the age of this exchange: use it unless told otherwise
        from .exchange import default_exchange

        sim_kw["exchange"] = default_exchange(rng if isinstance(rng, int) else 0)
    agents = r.scenario(int(n_agents or r.default("agents")), plant, **kw)
    return simulate(agents, controller, plant, float(seconds or r.default("seconds")), rng=rng, **sim_kw)


def summarize(traj: Trajectory, fidelity_dir: str | Path = "renders") -> dict:
    """:func:`consensus_summary` after the robot's disturbance start, with the fidelity report's
    summary (``<fidelity_dir>/fidelity_<robot>.json`` when it exists) cited under
    ``not_covered["state_outside_the_lpv_model"]``."""
    import json

    summ = consensus_summary(traj, after=traj.robot.disturbance_start(traj.events))
    path = Path(fidelity_dir) / f"fidelity_{traj.robot.name}.json"
    rep = None
    if path.is_file():
        try:
            d = json.loads(path.read_text())
            rep = {"summary": d.get("summary"), "trajectory": d.get("trajectory")}
        except (ValueError, OSError):
            rep = None
    entry = {"what": "the rigid body's departure from the LPV model it is certified on (linearisation and "
                     "trajectory errors against MuJoCo, by input amplitude): measured by the fidelity report, not covered",
             "fidelity_report": str(path), "command": f"python -m sim.fidelity {traj.robot.name}", "report": rep}
    covered_me = ((summ.get("envelope") or {}).get("covered") or {}).get("model_error")
    if covered_me and covered_me.get("run_inside_region"):
        # the certificate's model-error channel covers it, with the size sim.fidelity measured over the region
        covered_me.setdefault("measured_in_run", {})["state_outside_the_lpv_model"] = dict(
            entry, what="the rigid body's departure from the LPV model: covered by the certificate's model-error "
                        f"channel (size {covered_me.get('size')}, {covered_me.get('how')}); the run stayed inside the "
                        "region it was measured over")
        return summ
    summ["not_covered"] = dict(summ.get("not_covered") or {}, state_outside_the_lpv_model=entry)
    return summ


def load_controller_for(robot, path: str | Path | None):
    """(controller, plant): the controller from ``path`` (or the published gains of the robot's
    paper plant when None) and the plant it runs on, checked by content, not by name: the plant
    the controller carries (or, for a file without plant data, the robot's plant it fits) must
    have the robot's LPV interface (:meth:`sim.robots.Robot.plant_role`), and the controller's
    certificate must cover what the robot's run needs (:meth:`sim.robots.Robot.check_controller`).
    A controller that does not fit is a one-line ValueError naming the field."""
    from .robots import get

    r = get(robot)
    if path is None:
        plant = r.plants()["paper"]
        return lpvctrl.published_for(plant), plant
    ctrl = lpvctrl.load_controller(path)
    if ctrl.plant_data is not None:
        plant = ctrl.embedded_plant()
    else:  # files written before plant data was embedded: the robot's plant it fits, physical first
        fits = []
        for ref in reversed(list(r.plants().values())):
            try:
                ctrl.check_plant(ref)
                fits.append(ref)
            except ValueError:
                pass
        if not fits:
            ctrl.check_plant(r.plants()["paper"])  # raises, naming the dimensions
        plant = fits[0]
    try:
        ctrl.check_plant(plant)
        r.check_controller(ctrl, plant)
    except ValueError as exc:
        raise ValueError(f"controller file {path}: {exc}") from None
    return ctrl, plant


def physical_options(robot) -> tuple:
    """(plant name, plant, synthesis options, certificate options or None) of the robot's
    physical controller, from its plant file's ``[design]`` table (``plant.design``, the one
    place these options live): what :func:`physical_controller` synthesises and certifies."""
    from .robots import get

    r = get(robot)
    name = r.physical_plant
    if not name:
        raise ValueError(f"robot {r.name!r}: no physical plant (Robot.physical_plant); pass --controller")
    plant = r.load_plant(name)
    design = plant.design
    opts = {"mode": "vertex", **design.synthesis_options()}
    post = design.certificate_options()
    if not post or not (any(np.atleast_1d(post.get("mismatch", [0.0]))) or post.get("model_error")):
        return name, plant, opts, None
    cert_opts = {"delay_rate": opts.get("delay_rate", "grad"), "region": "box", **post}
    if opts.get("hold"):  # the controller is for a held u: so is its certificate
        if post.get("controller_rho", "common") != "common":
            raise ValueError(f"robot {r.name!r}: a hold certificate covers the plant-side mismatch only "
                             f"(controller_rho 'common'), got {post['controller_rho']!r}")
        cert_opts["hold"] = float(opts["hold"])  # part of the key: a certificate for another hold is not this one
    return name, plant, opts, cert_opts


def physical_controller(robot, cache_dir=None, progress: bool = False):
    """(controller, plant) of the robot's physical plant (``Robot.physical_plant``), synthesised
    and certified through the one cache (``lpvctrl.cached_synthesis``, default renders/cache)
    with the options of that plant file's ``[design]`` table (:func:`physical_options`). A
    missing cache entry is taken from the certified controller shipped with the plant file when
    there is one for this plant and these options (``lpvctrl.synth.shipped``: its held-loop
    certificates computed in this run from the stored multipliers, no solver), else synthesised.

    Options the synthesis does not take (``mismatch``, ``controller_rho``: MATH §9.3; a
    ``model_error``, with the hold: :func:`lpvctrl.certify.hold_certificate`) are
    certified after it with ``lpvctrl.certify`` (whole box, the same delay_rate); that
    certificate, its coverage and its gamma (the guarantee for the physical run) replace the
    synthesis certificate in the controller's info (the latter kept as
    ``info["certificate_synthesis"]``); it is cached in the same cache beside the controller
    (``lpvctrl.synth.cache.cached_certificate``), keyed by the controller's cache key and those
    options, and re-done when either changes.
    """
    import dataclasses

    name, plant, opts, cert_opts = physical_options(robot)
    ctrl, _, _ = lpvctrl.cached_synthesis(name, cache_dir, progress=progress, **opts)
    if cert_opts is None:
        return ctrl, plant
    from lpvctrl.synth.cache import cached_certificate

    try:
        cert, note = cached_certificate(name, plant, ctrl, cert_opts, cache_dir, progress=progress)
    except lpvctrl.CertificationError as exc:
        raise lpvctrl.CertificationError(f"physical controller of {robot!r}: {exc}", None) from None
    info = dict(ctrl.info, certificate=cert, coverage=cert["coverage"],
                certificate_synthesis=ctrl.info.get("certificate"))
    return dataclasses.replace(ctrl, gamma=float(cert["gamma_certified"]), info=info)._set_record(note), plant


#: words in a ``not_covered`` key that name the actuation: the hold of u, a servo, a lag, an actuator
_ACTUATION_WORDS = ("hold", "servo", "lag", "actuator")


def uncovered_actuation(not_covered: dict) -> list[str]:
    """The keys of a run's ``not_covered`` that are about the hold of u or an actuator (a
    certified run must list none: the demo exits 1 otherwise)."""
    return [k for k in (not_covered or {}) if any(w in k.lower() for w in _ACTUATION_WORDS)]


def run_label(robot, ctrl, plant) -> str:
    """"certified" for a controller of the robot's physical plant whose certificate passed (the
    envelope monitor then says whether the run stayed inside it), else "first round (not
    certified for the physics)"."""
    from .robots import get

    cert = (ctrl.info or {}).get("certificate") or {}
    r = get(robot)
    phys = r.physical_plant
    if phys and plant.name == phys and isinstance(cert, dict) and cert.get("passed") is True:
        return "certified" if r.actuators_modelled else CERTIFIED_EXCEPT_ACTUATORS
    return "first round (not certified for the physics)"


#: the label of a certified run on a robot whose actuators neither its plant nor its rig models
CERTIFIED_EXCEPT_ACTUATORS = "certified except its actuators (not modelled)"


def add_exchange_arguments(ap) -> None:
    """The exchange flags (one declaration, ``lpvctrl.app.flags.add_exchange_arguments``, the
    same as ``lpvctrl simulate``'s) and the stress flags, shared by sim.closedloop and sim.render."""
    from lpvctrl.app.flags import add_exchange_arguments as exchange_flags

    exchange_flags(ap)
    s = ap.add_argument_group("stress (outside the certificate when large enough)")
    s.add_argument("--push", type=float, default=None, metavar="FORCE_N",
                   help="push force on the pushed agent, N (hand-point robots)")
    s.add_argument("--gust", type=float, default=None, metavar="SPEED",
                   help="vertical gust speed on the gusted agents, m/s (VTOL)")


#: the largest magnitudes of the stress options (a 1e308 N push is finite but breaks the physics)
STRESS_LIMITS = {"push": 1e6, "gust": 1e3}


def exchange_from_args(args, ap=None):
    """The exchange profile of the parsed flags (None: continuous; the physics runs' default a
    round every ``sim.exchange.DEFAULT_PERIOD`` s: ``lpvctrl.app.flags.exchange_from_args``) and
    the scenario keywords of the stress flags. ValueError naming the flag."""
    from lpvctrl.app.flags import exchange_from_args as exchange

    from .exchange import DEFAULT_PERIOD

    kw = {}
    if args.push is not None:
        kw["push_force"] = (0.0, float(args.push))
    if args.gust is not None:
        kw["gust_wind"] = (0.0, float(args.gust))
    return exchange(args, DEFAULT_PERIOD), kw


def controller_from_args(robot, args):
    """--controller FILE, --published (the paper's gains), or the robot's physical controller."""
    from .robots import get

    if args.controller is not None or args.published or not get(robot).physical_plant:
        return load_controller_for(robot, args.controller)
    return physical_controller(robot, progress=True)


def print_envelope(env: dict, label: str = "") -> None:
    cert = env.get("certificate", {})
    print(f"envelope{label}: inside = {env['inside']} ({env['fraction_inside']:.1%} of the periods); "
          f"certificate of plant {cert.get('plant')!r}, gamma {fmt(cert.get('gamma'))} "
          f"({cert.get('checked', 'not recorded')})")
    width = max([28] + [len(n) for n in env["quantities"]])  # one column for every name (the region's are long)
    for name, q in env["quantities"].items():
        flag = "ok " if q["inside"] else "OUT"
        extra = "" if q["inside"] else f"  (worst at t = {q['t_worst_violation']:.2f} s, by {q['worst_excess']:.3g})"
        rng_txt = f"[{q['min']:.4g}, {q['max']:.4g}]" if q["min"] is not None else f"max {q['max']:.4g}"
        print(f"  [{flag}] {name:{width}s} {rng_txt:24s} bound {q['bound']}{extra}")


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m sim.closedloop`` (its shared flags from ``lpvctrl.app.flags``)."""
    from lpvctrl.app.flags import add_rerun_arguments, add_seed_arguments

    from .robots import names

    ap = argparse.ArgumentParser(prog="python -m sim.closedloop",
                                 description="Physics closed loop with the distributed controller")
    ap.add_argument("robot", choices=names(), help="a registered robot (e.g. unicycle)")
    ap.add_argument("--controller", default=None,
                    help="controller JSON (default: the robot's physical, certified controller)")
    ap.add_argument("--published", action="store_true", help="the paper's published gains (the figures' controller)")
    ap.add_argument("--agents", type=int, default=None, help="number of agents (default: the robot's)")
    ap.add_argument("--seconds", type=float, default=None, help="duration (default: the robot's)")
    add_seed_arguments(ap)
    ap.add_argument("--out", default=None, help="write the consensus summary JSON here")
    add_rerun_arguments(ap)
    add_exchange_arguments(ap)
    return ap


@entry_point("sim.closedloop")
def main(argv=None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from lpvctrl.app.flags import check_outputs

    ap = build_parser()
    args = ap.parse_args(argv)
    if args.agents is not None and args.agents < 2:
        ap.error(f"--agents: expected at least 2 agents, got {args.agents}")
    if args.seconds is not None and not args.seconds > 0:
        ap.error(f"--seconds: expected a positive duration, got {args.seconds}")
    # finite values at the door (--push nan ran into a MuJoCo-warning traceback and a stray
    # MUJOCO_LOG.TXT), and a run size the scene and the recorder can hold
    check_finite_args(args, STRESS_LIMITS)
    check_physics_run(args.agents, args.seconds)
    if args.controller and args.published:
        ap.error("--published: expected either --controller FILE or --published, got both")
    check_outputs(args, {"out": ".json", "rerun": ".rrd"})
    exchange, kw = exchange_from_args(args)
    from .robots import get

    robot = get(args.robot)  # the one place the name is resolved: everything below gets the Robot
    ctrl, plant = controller_from_args(robot, args)
    try:
        traj = run_scenario(robot, ctrl, args.agents, args.seconds, rng=args.seed, plant=plant, progress=True,
                            exchange=exchange, **kw)
    except TypeError as exc:  # a stress flag the robot's scenario does not take
        raise ValueError(f"{args.robot}: {exc}") from None
    summ = dict(summarize(traj), label=run_label(robot, ctrl, plant))
    keys = ("initial", "peak_after_disturbance", "t_peak", "final", "final_disagreement",
            "settling_time_5pct", "switches", "realtime_factor")
    print(f"{args.robot} x{traj.n_agents} [{summ['label']}]: " + ", ".join(f"{k} = {summ[k]:.4g}" for k in keys))
    print_envelope(summ["envelope"])
    if args.out:
        lpvctrl.write_json_atomic(summ, args.out)
        print(f"wrote {args.out}")
    if args.rerun:
        from .recording import write_physics_recording

        write_physics_recording(traj, traj.scene.model, args.rerun, plant=plant)
        print(f"wrote {args.rerun}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
