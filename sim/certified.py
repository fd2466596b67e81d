"""The certified controllers shipped with the project (``lpvctrl.synth.shipped``): write, check.

``python -m sim.certified check [ROBOT ...]``  re-check every robot's shipped controller (its
    plant and options by content, then each held-loop certificate from the stored multipliers:
    numpy eigenvalues of every vertex LMI and on a grid between them, the frozen spectra; no
    solver). Exit 1 if one fails, 0 if all hold.
``python -m sim.certified write ROBOT [ROBOT ...]``  write ``lpvctrl/examples/certified/<plant>.json``
    from the robot's physical controller in the one cache (synthesised there first if missing:
    minutes), with the multipliers of its certificates (their analysis LMIs are answered by the
    witness store when the cache solved them; otherwise solved again). Each written file is
    re-checked as ``check`` does before it replaces the old one.
``python -m sim.certified witnesses``  solve the paper's certificates afresh (the published
    gains' and the paper examples' syntheses', as the main job runs them; about a minute) and
    replace ``lpvctrl/examples/witness`` with their witnesses and failure markers
    (``lpvctrl.lmi.witness``): a fresh clone then re-checks those certificates instead of solving them. Run it when a test says the
    shipped witnesses no longer answer the published certificates.
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # entry point: choose the GL backend before MuJoCo loads
    os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402
import time  # noqa: E402

from ._cli import entry_point  # noqa: E402

__all__ = ["main", "check_robot", "write_robot", "write_witnesses", "PAPER_PLANTS"]

#: the paper's examples, whose certificates the main job computes (the published gains' and the
#: vertex syntheses')
PAPER_PLANTS = ("unicycle", "vtol")


def _robots(names) -> list[str]:
    from .robots import ROBOTS, get

    if not names:
        return [r for r in ROBOTS if get(r).physical_plant]
    for n in names:
        if not get(n).physical_plant:
            raise ValueError(f"robot {n!r}: no physical plant (Robot.physical_plant), so no shipped controller")
    return list(names)


def check_robot(robot: str, path=None) -> tuple[bool, str]:
    """(passed, one line) for the robot's shipped controller (or the file ``path``), re-checked."""
    from lpvctrl.console import fmt
    from lpvctrl.synth import shipped
    from lpvctrl.synth.cache import full_options

    from .closedloop import physical_options

    t = time.perf_counter()
    name, plant, opts, cert_opts = physical_options(robot)
    full = full_options(opts)
    sc = shipped.find(name, plant, full, path=path)
    label = shipped.shipped_path(name).name
    if sc is None:
        where = shipped.shipped_path(name) if path is None else path
        why = "its reason above" if Path(where).is_file() else f"no file {where}"
        return False, f"{robot}: no shipped controller usable for {name} ({why})"
    try:
        ctrl, cert = sc.controller(plant, full)
        lines = [f"synthesis certificate gamma {fmt(cert.gamma_certified)}"]
        if cert_opts is not None:
            c2 = sc.certificate(plant, ctrl, cert_opts)
            if c2 is None:
                return False, f"{robot}: {label} holds no certificate for {cert_opts}"
            if not c2.passed:
                return False, f"{robot}: {label}: its certificate does not hold:\n{c2.summary()}"
            lines.append(f"physical certificate gamma {fmt(c2.gamma_certified)} "
                         f"(max eig {fmt(c2.checks[0].data.get('max_eig', float('nan')))})")
    except ValueError as exc:
        return False, f"{robot}: {label} not used: {exc}"
    return True, f"{robot}: {label} holds: " + ", ".join(lines) + f" ({time.perf_counter() - t:.1f} s, no solver)"


def write_robot(robot: str, cache_dir=None, progress: bool = True, controller=None):
    """Write the robot's shipped file from its physical controller (the one cache), or from the
    controller file ``controller`` (e.g. a cache entry written by an earlier version of the code)."""
    import lpvctrl
    from lpvctrl.synth import shipped
    from lpvctrl.synth.cache import full_options

    from .closedloop import physical_options

    name, plant, opts, cert_opts = physical_options(robot)
    full = full_options(opts)
    if controller is not None:
        from .closedloop import load_controller_for

        ctrl, _ = load_controller_for(robot, controller)
        ctrl.check_plant(plant)
    else:
        ctrl, _, _ = lpvctrl.cached_synthesis(name, cache_dir, progress=progress, **opts)
    certs = shipped.held_certificates(plant, ctrl, full, cert_opts)
    from lpvctrl.atomic import atomic_output

    final = shipped.shipped_path(name)
    with atomic_output(final) as tmp:  # re-checked before it replaces the old file
        shipped.write(name, plant, ctrl, full, certs, path=tmp)
        ok, line = check_robot(robot, path=tmp)
        if not ok:
            raise ValueError(f"the file written does not pass its own re-check: {line}")
    return final, line


def write_witnesses() -> tuple[Path, int]:
    """Solve the paper's certificates with an empty store (the shipped witnesses not looked up) and
    replace :data:`lpvctrl.lmi.witness.SHIPPED_FOLDER` with the witnesses found: (folder, count)."""
    import shutil
    import tempfile

    import lpvctrl
    from lpvctrl.app.api import certify_controller
    from lpvctrl.atomic import atomic_output
    from lpvctrl.lmi import witness
    from lpvctrl.paper.published import published_controller

    if not witness.enabled():
        raise ValueError("LPVCTRL_WITNESS=0: the witness store is off, so no witness would be kept")
    dest = witness.SHIPPED_FOLDER
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        before, shipped_before = witness.use_folder(d / "witness"), witness.SHIPPED_FOLDER
        witness.SHIPPED_FOLDER = None
        witness.clear_memory()
        try:
            for name in PAPER_PLANTS:  # as the main job's jobs "published" and "example" run them
                certify_controller(published_controller(name), name)
                lpvctrl.cached_synthesis(name, d / "cache", mode="vertex")
        finally:
            witness.use_folder(before)
            witness.SHIPPED_FOLDER = shipped_before
            witness.clear_memory()
        found = sorted(f for f in (d / "witness").iterdir() if f.suffix in (".npz", ".failed"))
        if not found:
            raise ValueError("no witness was stored: nothing solved?")
        dest.mkdir(parents=True, exist_ok=True)
        for f in found:
            with atomic_output(dest / f.name) as tmp:
                shutil.copyfile(f, tmp)
        keep = {f.name for f in found}
        for old in dest.iterdir():
            if old.suffix in (".npz", ".failed") and old.name not in keep:
                old.unlink()
    return dest, len(found)


@entry_point("python -m sim.certified")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.certified", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    ap.add_argument("action", choices=["check", "write", "witnesses"],
                    help="re-check the shipped files, write them from the cache, or write the paper's shipped witnesses")
    ap.add_argument("robots", nargs="*", metavar="ROBOT", help="robots with a physical plant (default: every one)")
    ap.add_argument("--controller", metavar="FILE", default=None,
                    help="write: the controller file to ship (one robot; default: its physical controller from the cache)")
    args = ap.parse_args(argv)
    if args.controller is not None and (args.action != "write" or len(args.robots) != 1):
        ap.error(f"--controller: expected with 'write' and one ROBOT, got {args.action!r} and {len(args.robots)} robots")
    if args.action == "witnesses":
        if args.robots or args.controller is not None:
            ap.error("witnesses: takes no ROBOT and no --controller (it writes the paper examples' witnesses)")
        folder, n = write_witnesses()
        print(f"wrote {n} witnesses into {folder}", flush=True)
        return 0
    robots = _robots(args.robots)
    failed = 0
    for r in robots:
        if args.action == "write":
            path, line = write_robot(r, controller=args.controller)
            print(f"wrote {path}: {line}", flush=True)
        else:
            ok, line = check_robot(r)
            failed += not ok
            print(line, flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
