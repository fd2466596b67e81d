"""Running a campaign on Dask: a LocalCluster by default, or any scheduler by address.

:func:`run_campaign` validates the spec and the output location, creates (or reopens) the
results store, submits every scenario that is not done as one Dask task
(:func:`lpvctrl.campaign.tasks.run_scenario`), and writes results in batches as futures
complete (:class:`lpvctrl.campaign.store.ResultStore`). Submission is windowed (a bounded number
of futures in flight), so memory stays flat for any campaign size. Nothing here is a process
pool or a queue of our own: Dask schedules, retries lost workers and moves data.

Ctrl-C: the results that have arrived are written, the remaining futures are cancelled, the
cluster is closed, and KeyboardInterrupt propagates (the CLI exits 130).
"""

from __future__ import annotations

import logging
import math
import os
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from lpvctrl.campaign.spec import CampaignSpec
from lpvctrl.campaign.store import ResultStore, controller_sha256, create_store, git_commit
from lpvctrl.campaign.tasks import STATUS, resolve_engine, run_scenario

__all__ = ["run_campaign", "campaign_context", "certified_gamma", "check_output", "dask_client",
           "gather_interruptible", "check_campaign_size",
           "check_workers", "scenario_bytes", "axis_values"]


def certified_gamma(spec: CampaignSpec | str, plant, ctrl) -> tuple[float, str]:
    """(gamma_certified or nan, what it covers) per the spec's ``gamma_certified`` source (or
    the source itself: "certify", "controller" or "none")."""
    source = spec if isinstance(spec, str) else spec.gamma_source
    cover = ("||z||_2 <= gamma ||w||_2 from zero initial state, for every rho(t) in the plant box with |rho'| "
             "within its rate bound, tau = tau(rho(t)), and any switching among pattern families whose "
             "eigenvalues lie in the design range (MATH §3.4)")
    if source == "none":
        return math.nan, "not certified (gamma_certified = 'none' in the spec)"
    if source == "controller":
        cert = dict(ctrl.info).get("certificate", {})
        g = cert.get("gamma_certified")
        if g is None or not cert.get("passed"):
            raise ValueError(f"gamma_certified: 'controller' asks for the certificate recorded in the controller, "
                             "but the controller records no passed certificate; use 'certify'")
        from lpvctrl.certify.certificate import Coverage
        from lpvctrl.model.controller import record_note, recorded_coverage

        raw = recorded_coverage(ctrl)
        if raw is not None:  # what this certificate covers, in its own words (any rate, a hold, a mismatch, ...)
            try:
                cover = ("||z||_2 <= gamma ||w||_2 from zero initial state; covers: "
                         + "; ".join(Coverage.from_dict(raw).lines()))
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(f"gamma_certified: 'controller': the certificate's coverage record is unreadable "
                                 f"({exc})") from None
        return float(g), cover + f"; certificate {record_note(ctrl)}"
    from lpvctrl.certify.certificate import certify
    from lpvctrl.lmi.synthesis import points_per_axis

    k = points_per_axis(plant, dict(ctrl.info).get("mode", "vertex"), dict(ctrl.info).get("grid"))
    cert = certify(plant, ctrl, synthesis_points_per_axis=k)
    if cert.gamma_certified is None:
        return math.nan, "the certificate's analysis LMI failed: no gamma certified"
    return float(cert.gamma_certified), cover + f"; certificate {'PASSED' if cert.passed else 'FAILED'} when run"


def axis_values(spec: CampaignSpec, name: str) -> list:
    """Every value (or, for a continuous draw, the ends of the range) that axis ``name`` takes
    in the sweep: its grid list, its fixed value, its draw's choices or [low, high], else the default."""
    if name in spec.grid:
        return list(spec.grid[name])
    if name in spec.fixed:
        return [spec.fixed[name]]
    if name in spec.random:
        kind, args = spec.random[name]
        return list(args)
    return [spec.axes[name].default] if name in spec.axes else []


def scenario_bytes(spec: CampaignSpec, plant, ctrl) -> tuple[float, dict]:
    """Estimated peak bytes of the largest netsim scenario of ``spec`` on one worker (its recorded
    arrays: T samples x N agents x (2n + nu + ny + nz + nw) float64, twice over as the run file
    writer copies them) and that scenario's sizes. The largest N, the longest duration, the
    smallest step and record_every among the values the sweep takes."""
    from lpvctrl.netsim.network import Network, default_step, network_patterns

    num = lambda vals: [v for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)]  # noqa: E731
    N = max(num(axis_values(spec, "agents")) or [plant.patterns.N])
    duration = max(num(axis_values(spec, "duration")) or [20.0])
    steps = num(axis_values(spec, "step"))
    if len(steps) < len(axis_values(spec, "step")) or not steps:  # 'none' among them: the loop's own step
        pats, eig, _ = network_patterns(plant, None)
        steps.append(default_step(Network(plant, ctrl, pats, eig)))
    h = min(steps)
    if not h > 0:
        raise ValueError(f"spec {spec.source}: step: expected positive integration steps, given {h}")
    k = max(1, min(int(v) for v in num(axis_values(spec, "record_every")) or [1]))
    T = duration / h / k + 1
    width = 2 * plant.n + plant.nu + plant.ny + plant.nz + plant.nw
    return 2 * 8.0 * T * N * width, {"agents": N, "duration": duration, "step": h, "record_every": k}


def check_campaign_size(spec: CampaignSpec, plant, ctrl) -> None:
    """Refuse, before the store is created or a worker starts, a netsim campaign whose largest
    scenario would not fit in $LPVCTRL_MAX_MEMORY_GB on one worker ([fixed] agents = 1000000 took
    a worker to 9.4 GB; under a memory cap every scenario then failed)."""
    if spec.engine != "netsim":
        return
    from lpvctrl.lmi.size import memory_limit_bytes

    est, big = scenario_bytes(spec, plant, ctrl)
    limit = memory_limit_bytes()
    if est > limit:
        raise ValueError(
            f"spec {spec.source}: agents/duration: the largest scenario ({big['agents']} agents for {big['duration']:g} s "
            f"at a step of {big['step']:g} s, record_every {big['record_every']}) would need about {est / 1e9:.3g} GB "
            f"per worker, above the limit of {limit / 1e9:.3g} GB; use fewer agents, a shorter duration or a larger "
            "record_every (or raise the limit with LPVCTRL_MAX_MEMORY_GB=...)")


def check_workers(workers, scheduler) -> None:
    """--workers / --scheduler checked before anything is created (--workers 0 was refused only
    after the store had been written)."""
    if scheduler is not None and workers is not None:
        raise ValueError("give either --workers K (a local cluster) or --scheduler ADDRESS, not both")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or not 1 <= int(workers) <= 1024):
        raise ValueError(f"--workers: expected a positive integer (at most 1024), given {workers!r}")


def campaign_context(spec: CampaignSpec) -> dict[str, str]:
    return {"plant": spec.resolve(spec.plant), "controller": spec.resolve(spec.controller),
            "gamma_source": spec.gamma_source}


def check_output(out: str | Path, spec: CampaignSpec) -> bool:
    """Check the output location before any work; True if it holds this campaign (resume)."""
    import zarr

    out = Path(out)
    if out.suffix != ".zarr":
        raise ValueError(f"--out: expected a results store name ending in .zarr, given {str(out)!r}")
    if not out.parent.is_dir():
        raise ValueError(f"--out: the folder {str(out.parent)!r} does not exist")
    if not out.exists():
        return False
    if not (out / ".zgroup").is_file():
        raise ValueError(f"--out: {str(out)!r} exists and is not a results store; remove it or choose another name")
    from lpvctrl.campaign.store import check_attrs, data_variables

    data_variables(out)  # its metadata readable (a '{not json' .zattrs was a JSON traceback naming no file)
    g = zarr.open_group(str(out), mode="r", zarr_format=2)
    check_attrs(out, g.attrs)  # the recorded spec and gamma as written
    if g.attrs.get("spec_digest") != spec.digest():
        raise ValueError(f"--out: {str(out)!r} holds a different campaign (spec digest "
                         f"{str(g.attrs.get('spec_digest'))[:12]}, this spec {spec.digest()[:12]}); "
                         "choose another name to start afresh")
    return True


def dask_client(workers: int | None = None, scheduler: str | None = None):
    """(client, cluster or None): a client of ``scheduler``, or of a new LocalCluster of
    ``workers`` processes with one thread each (default: the number of CPUs)."""
    from dask.distributed import Client, LocalCluster

    check_workers(workers, scheduler)
    if scheduler is not None:
        try:
            return Client(scheduler, timeout=30), None
        except OSError as exc:
            raise ValueError(f"--scheduler: no Dask scheduler answers at {scheduler!r} ({exc})") from None
    k = (os.cpu_count() or 1) if workers is None else int(workers)
    if k < 1:
        raise ValueError(f"--workers: expected a positive integer, given {workers!r}")
    # the workers' own log at CRITICAL only: what fails in a task comes back with its result (the
    # campaign records it, the falsifier raises it), and a stop (Ctrl-C, SIGTERM) closing the
    # scheduler under a busy worker made it print a heartbeat traceback ("Failed to communicate
    # with scheduler"), seen in CI after the clean one-line stop message
    cluster = LocalCluster(n_workers=k, threads_per_worker=1, processes=True, dashboard_address=":0",
                           silence_logs=logging.CRITICAL)
    return Client(cluster), cluster


def gather_interruptible(futures: list) -> list:
    """The futures' results in their order, as ``client.gather`` gives them (a task's error is
    raised), waited for through ``as_completed``: its wait is a threading condition, so Ctrl-C
    (or SIGTERM, raised as :class:`lpvctrl.atomic.Terminated`) while waiting stops cleanly.
    ``client.gather`` and ``Future.result`` wait in distributed's ``sync()``, whose
    KeyboardInterrupt handler can run before the coroutine it cancels exists (distributed
    2026.8.0: "NameError: cannot access free variable 'future'", a traceback on stderr)."""
    from concurrent.futures import CancelledError

    from dask.distributed import as_completed

    pos = {f.key: k for k, f in enumerate(futures)}
    if len(pos) != len(futures):
        raise ValueError("gather_interruptible: the futures must have distinct keys (submit with pure=False)")
    out: list = [None] * len(futures)
    for f, res in as_completed(futures, with_results=True, raise_errors=True):
        if f.cancelled() or isinstance(res, CancelledError):
            raise CancelledError(f"task {f.key} was cancelled on the cluster")
        out[pos[f.key]] = res
    return out


def _peak_rss_mb() -> float:
    """This process's peak resident memory, MB: VmHWM of its own address space (ru_maxrss would
    carry the high-water mark of the process a worker was forked from)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_campaign(spec: CampaignSpec, out: str | Path, *, workers: int | None = None, scheduler: str | None = None,
                 progress: bool = True, batch: int = 256, flush_seconds: float = 5.0, retry_failed: bool = False,
                 limit: int | None = None, client=None) -> dict[str, Any]:
    """Run (or resume) the campaign ``spec`` into ``out`` (.zarr); returns a summary dict.

    limit: run at most this many of the pending scenarios (a measured fraction); client: an
    existing dask.distributed Client to use instead of making one (it is not closed).
    """
    from lpvctrl.model.plantfile import load_plant
    from lpvctrl.netsim.network import controller_for

    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ValueError(f"--batch: expected a positive integer, given {batch!r}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 0):
        raise ValueError(f"--limit: expected a non-negative integer, given {limit!r}")  # -5 sliced off the last 5
    if client is None:
        check_workers(workers, scheduler)
    resume = check_output(out, spec)
    ctx = campaign_context(spec)
    eng = resolve_engine(spec.engine)
    plant = load_plant(ctx["plant"])
    ctrl = controller_for(ctx["controller"], plant)
    check_campaign_size(spec, plant, ctrl)
    if resume:
        import zarr

        attrs = dict(zarr.open_group(str(out), mode="r", zarr_format=2).attrs)
        gamma = float(attrs.get("gamma_certified", math.nan))
    else:
        gamma, cover = certified_gamma(spec, plant, ctrl)
        __version__ = sys.modules["lpvctrl"].__version__  # the parent package, loaded before this module

        attrs = {"spec": spec.text(), "spec_digest": spec.digest(), "spec_source": spec.source, "name": spec.name,
                 "engine": spec.engine, "plant": spec.plant, "controller": spec.controller,
                 "controller_sha256": controller_sha256(ctrl), "gamma_certified": gamma, "gamma_covers": cover,
                 "lpvctrl_version": __version__, "git_commit": git_commit(), "dims": list(spec.dims),
                 "metrics": dict(eng.metrics)}
        create_store(out, spec, eng.metrics, attrs)
    store = ResultStore(out, spec, eng.metrics)  # every chunk checked: what a damaged chunk held is redone
    if store.lost[1]:
        print(f"campaign: {out}: damaged chunks ({store.lost[1]}); {store.lost[0]} finished scenarios lost their "
              "results and run again", file=sys.stderr)
    done = store.done_mask().reshape(-1)
    if retry_failed:
        import zarr

        st = np.asarray(zarr.open_group(str(out), mode="r", zarr_format=2)["status"][...]).reshape(-1)
        done &= st != 2
    todo = np.flatnonzero(~done)
    # draw-major order: every grid cell of draw 0, then of draw 1, ...; a prefix of the run (an
    # interrupted or --limit run) then covers the whole grid evenly
    todo = todo[np.argsort(np.unravel_index(todo, spec.shape)[-1], kind="stable")]
    if limit is not None:
        todo = todo[: int(limit)]
    summary: dict[str, Any] = {"scenarios": spec.size, "skipped": int(spec.size - (~done).sum()),
                               "submitted": int(todo.size), "gamma_certified": gamma, "out": str(out)}
    if todo.size == 0:
        summary.update(completed=0, wall_s=0.0, status={}, interrupted=False)
        return summary
    rv = spec.random_values()
    own = client is None
    cluster = None
    if own:
        client, cluster = dask_client(workers, scheduler)
    summary["workers"] = len(client.nthreads())
    from dask.distributed import as_completed

    bar = None
    if progress:
        from lpvctrl.console import progress_bar

        bar = progress_bar(progress, int(todo.size), f"campaign {spec.name}", "scenario")
    counts = {v: 0 for v in STATUS.values()}
    t0 = time.perf_counter()
    last_flush = t0
    window = max(256, 64 * max(1, summary["workers"] or 1))
    it = iter(todo.tolist())
    tag = spec.digest()[:10]

    def submit(i: int):
        return client.submit(run_scenario, spec.engine, ctx, i, spec.scenario(i, rv), key=f"scenario-{tag}-{i}",
                             pure=False)

    futures = {}
    # results arrive with their futures: no Future.result() (distributed's sync(), which a Ctrl-C
    # can catch half set up; see gather_interruptible)
    ac = as_completed(with_results=True, raise_errors=False)
    interrupted = False
    try:
        for i in it:
            f = submit(i)
            futures[f.key] = (f, i)
            ac.add(f)
            if len(futures) >= window:
                break
        for f, res in ac:
            _, i = futures.pop(f.key)
            if f.status == "error" or f.cancelled() or not isinstance(res, dict):
                # a worker lost for good, a scheduler error: record, go on
                exc = res[1] if f.status == "error" else res
                res = {"index": i, "status": 2, "error": f"{type(exc).__name__}: {exc} (on the cluster)",
                       "metrics": {}, "seconds": math.nan}
            f.release()
            store.add(res)
            counts[STATUS[res["status"]]] += 1
            if res["status"] == 2 and "first_error" not in summary:
                summary["first_error"] = {"index": int(res["index"]), "error": str(res["error"])}
            if bar is not None:
                bar.update(1)
            nxt = next(it, None)
            if nxt is not None:
                g = submit(nxt)
                futures[g.key] = (g, nxt)
                ac.add(g)
            now = time.perf_counter()
            if store.pending >= batch or now - last_flush >= flush_seconds:
                store.flush()
                last_flush = now
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        store.flush()
        wall = time.perf_counter() - t0
        if bar is not None:
            bar.close()
        try:
            if futures:
                client.cancel([f for f, _ in futures.values()])
            if not interrupted:
                mem = client.run(_peak_rss_mb)
                summary["worker_peak_rss_mb"] = {str(k): float(v) for k, v in mem.items()}
        finally:
            if own:
                client.close()
                if cluster is not None:
                    cluster.close()
        summary.update(completed=sum(counts.values()), wall_s=wall, status={k: v for k, v in counts.items() if v},
                       interrupted=interrupted,
                       scenarios_per_s=sum(counts.values()) / wall if wall > 0 else math.nan)
    return summary
