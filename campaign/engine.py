"""The Dask engine: plan the runs, keep what a previous run of the same spec wrote, compute the missing
chunks on a cluster, then assemble runs.parquet and write campaign.json, campaign.md and the figures.

* Cluster: by default an in-process :class:`distributed.LocalCluster` (``workers`` single-threaded
  workers in this process, Dask's in-process transport; its HTTP routes on 127.0.0.1 only; the compiled
  loop is called through ctypes, which releases the GIL, so the workers run in parallel); with
  ``scheduler`` an existing cluster (``dask scheduler`` and ``dask worker`` elsewhere: the workers need
  platoon-smo installed and a C compiler).
* Chunks: consecutive runs, ``spec.chunk`` per task (from the spec, never from the cluster, so that
  the part files are the same whatever computed them).  At most ``3 x threads`` chunks are in flight;
  each part file is written atomically by this process as soon as its chunk returns, so a killed
  campaign loses at most the chunks in flight.
* Determinism: a run's outcome depends on its inputs only (its seed comes from the campaign seed and
  its index, :func:`platoon_smo.campaign.spec.derive_seeds`), and the statistics are computed from
  the assembled table in run order: the files are the same for any number of workers, locally or
  through a scheduler (timings are printed, never written).
"""

from __future__ import annotations

import dataclasses
import logging
import platform
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from platoon_smo.common.errors import AssumptionViolated, ModelError, ParameterError
from platoon_smo.common.io import write_json
from platoon_smo.common.limits import MAX_CAMPAIGN_WORKERS
from platoon_smo.common.progress import Progress

from .report import information_limit, targets, write_report
from .spec import SEC6_CLASSES, CampaignSpec, chunk_ranges, params_fields, plan
from .stats import aggregate, rounded
from .store import Store
from .worker import WorkerSpec, run_chunk

__all__ = ["CampaignResult", "run_campaign", "prepare", "versions", "worker_spec", "local_cluster", "CONNECT_TIMEOUT"]

#: how long the client tries to reach ``--scheduler`` before giving up
CONNECT_TIMEOUT = "15s"


@dataclass
class CampaignResult:
    """What a campaign did (timings are for the caller; none of them is written to DIR)."""

    out: Path
    runs: int
    chunks: int
    computed: int  #: chunks computed by this call
    reused: int  #: chunks found valid in DIR
    invalid: int  #: part files found invalid, deleted and computed again
    seconds: float  #: wall time of this call
    cluster_seconds: float  #: wall time from submitting the first chunk to the last part written
    compute_seconds: float  #: sum over computed chunks of their wall time on the workers
    loop_seconds: float  #: of which inside the compiled loop of the measured runs
    threads: int  #: worker threads of the cluster (0 if nothing was computed)
    summary: dict

    def __repr__(self) -> str:
        return (f"CampaignResult({self.runs} runs, {self.computed}/{self.chunks} chunks computed, "
                f"{self.reused} reused, {self.seconds:.1f} s)")


def versions() -> dict:
    """Versions of the package and of what computes and stores the runs (part of campaign.json)."""
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist in ("platoon-smo", "numpy", "scipy", "dask", "distributed", "pyarrow"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def worker_spec(spec: CampaignSpec, build_dir: str | Path | None = None) -> WorkerSpec:
    """What every chunk of ``spec`` carries to its worker."""
    return WorkerSpec(params_fields(spec.params), spec.dt, spec.method, spec.t_end, spec.link,
                      None if build_dir is None else str(build_dir))


def prepare(spec: CampaignSpec) -> None:
    """Client-side checks before anything is written: every (design, tau) has an observer, and the
    designs of the stealthy and non-stealthy classes have y1 = y~(2) (`thm:undetectable`).

    Raises
    ------
    ParameterError
        Naming the design and why it cannot run.
    """
    from platoon_smo.designer.numeric import numeric_design

    seen: dict = {}
    for cell in spec.cells:
        for d in cell.axes["design"].values:
            for tau in sorted(set(cell.axes["tau"].grid_values()) | {spec.params.tau}):  # + the nominal point
                key = (d, float(tau))
                if key not in seen:
                    order_s, h_s = d.split(":")
                    P = dataclasses.replace(spec.params, tau=float(tau))
                    try:
                        seen[key] = numeric_design(tuple(int(c) for c in order_s), int(h_s), params=P)
                    except (AssumptionViolated, ModelError) as exc:
                        raise ParameterError(f"attack[{cell.index}].sweep.design = {d!r} (tau = {tau:g}): no "
                                             f"observer: {exc}") from None
                nd = seen[key]
                if cell.cls in SEC6_CLASSES[1:] and tuple(nd.ext.y1) != (2,):
                    raise ParameterError(f"attack[{cell.index}] ({cell.cls}) follows thm:undetectable, stated for "
                                         f"y1 = y~(2); design {d!r} has y1 = y~{list(nd.ext.y1)}")


def local_cluster(workers: int, tcp: bool = False):
    """The default in-process LocalCluster: ``workers`` single-threaded workers, no dashboard.

    By default the scheduler and the workers talk through Dask's in-process transport; ``tcp=True``
    listens on 127.0.0.1 instead, so that another client can reach it (tests, bench).
    """
    from dask.distributed import LocalCluster

    kw = {"protocol": "tcp", "host": "127.0.0.1"} if tcp else {}
    # the scheduler always serves HTTP (health and metrics routes, even without a dashboard): on the
    # loopback interface and a free port, never on 0.0.0.0:8787
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=False, dashboard_address="127.0.0.1:0",
                        worker_dashboard_address="127.0.0.1:0",
                        silence_logs=logging.ERROR, **kw)


@contextmanager
def _signals_deferred():
    """SIGINT, SIGTERM and SIGHUP that arrive within the block are delivered after it, never inside it.

    The cluster's shutdown runs under it: a KeyboardInterrupt inside ``cluster.close()`` left Dask's threads
    running into the interpreter's finalisation (exit -6, "Python runtime state: finalizing") or escaped
    main() (exit -2).  Python runs signal handlers in the main thread whichever thread the kernel picks,
    so the handlers are replaced (a signal mask of the main thread alone would not do).
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    sigs = [s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None]
    old = {s: signal.signal(s, lambda signum, frame: pending.append(signum)) for s in sigs}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    for s in dict.fromkeys(pending):  # once each, to the handlers in force again
        signal.raise_signal(s)


@contextmanager
def _client(scheduler: str | None, workers: int):
    from dask.distributed import Client

    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ParameterError(f"--scheduler {scheduler!r}: cannot connect ({type(exc).__name__}: {exc})") from None
        try:
            try:
                client.wait_for_workers(1, timeout=30)
            except (TimeoutError, OSError) as exc:
                raise ParameterError(f"--scheduler {scheduler!r} has no worker after 30 s ({exc}); start one with "
                                     f"`dask worker {scheduler}`") from None
            yield client
        finally:
            with _signals_deferred():
                client.close()
        return
    cluster = local_cluster(workers)
    client = Client(cluster)
    try:
        with _blas_restored():  # the workers limit BLAS to one thread: give the caller its own limits back
            yield client
    finally:
        with _signals_deferred():  # a shutdown that is interrupted leaves threads behind
            client.close()
            cluster.close()


@contextmanager
def _blas_restored():
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        yield
        return
    with threadpool_limits(1):
        yield


def _default_workers() -> int:
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def run_campaign(spec: CampaignSpec, out: str | Path, spec_text: str, scheduler: str | None = None,
                 workers: int | None = None, build_dir: str | Path | None = None, progress: bool | None = None,
                 command: str | None = None, figures: bool = True) -> CampaignResult:
    """Run (or resume) a campaign into ``out``; see the module docstring.

    Parameters
    ----------
    spec : the validated spec (:func:`platoon_smo.campaign.spec.load_spec`)
    out : the campaign directory
    spec_text : the spec file's text (copied to DIR/spec.toml)
    scheduler : address of an existing Dask scheduler; None starts a LocalCluster
    workers : LocalCluster workers (default: the CPUs available); not with ``scheduler``
    build_dir : the compiled loop's cache on the workers (default theirs)
    progress : draw the progress bar (default: when stderr is a terminal)
    command : the command line shown in campaign.md (default ``platoon-smo campaign SPEC --out DIR``)
    figures : also draw the figures (campaign.md and campaign.json are always written)

    Raises
    ------
    ParameterError
        A directory holding another campaign or other files, a design without observer, an unreachable
        scheduler; nothing is written then.
    """
    t_start = time.perf_counter()
    if scheduler and workers is not None:
        raise ParameterError("--workers sets the size of the local cluster; with --scheduler the cluster's own "
                             "workers run the chunks (give one or the other)")
    workers = _default_workers() if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_CAMPAIGN_WORKERS:
        raise ParameterError(f"--workers must be an integer in 1..{MAX_CAMPAIGN_WORKERS}; got {workers!r}")
    out = Path(out)
    store = Store(out, spec.hash, spec.name)
    with store.locked():  # one campaign per folder at a time: a second one is refused (exit 2)
        store.check()
        prepare(spec)
        table = plan(spec)
        n = int(table["run"].size)
        ranges = chunk_ranges(n, spec.chunk)
        done, invalid = store.done(ranges, table) if (out / "manifest.json").exists() else (set(), [])
        todo = [c for c in range(len(ranges)) if c not in done]
        ws = worker_spec(spec, build_dir)
        comp_s = loop_s = cluster_s = 0.0
        threads = 0
        if todo:
            with _client(scheduler, workers) as client:  # connect before writing anything
                store.init(spec.normalized, spec_text)
                threads = sum(client.nthreads().values())
                comp_s, loop_s, cluster_s = _compute(client, ws, table, ranges, todo, store, progress)
        else:
            store.init(spec.normalized, spec_text)
        t = store.assemble(len(ranges), n)
        cols = {k: _numpy(t.column(k)) for k in t.column_names}
        builds = sorted({b for b in cols["build"].tolist() if b})
        summary = rounded(aggregate(cols, spec, versions(), builds))
        summary["information_limit"] = information_limit(spec.params, summary["detection"])  # the yardstick
        summary["targets"] = targets(summary)  # the detection-coverage issue's targets, judged
        write_json(out / "campaign.json", summary)
        write_report(summary, out, command or f"platoon-smo campaign {spec.source} --out DIR", figures=figures)
        store.record_files()  # 'platoon-smo check' compares the outputs with these hashes
    return CampaignResult(out, n, len(ranges), len(todo), len(done), len(invalid), time.perf_counter() - t_start,
                          cluster_s, comp_s, loop_s, threads, summary)


def _numpy(col) -> np.ndarray:
    a = col.to_numpy(zero_copy_only=False)
    return a.astype(object) if a.dtype.kind in "OUS" else a


def _compute(client, ws: WorkerSpec, table: dict, ranges, todo, store: Store, progress) -> tuple[float, float, float]:
    """Submit the missing chunks (at most 3 x threads in flight) and write each part as it returns."""
    from dask.distributed import as_completed

    threads = max(1, sum(client.nthreads().values()))
    window = max(4, 3 * threads)
    pending = iter(todo)
    ac = as_completed()
    owner: dict = {}

    def submit() -> bool:
        c = next(pending, None)
        if c is None:
            return False
        lo, hi = ranges[c]
        fut = client.submit(run_chunk, ws, {k: v[lo:hi] for k, v in table.items()}, pure=False)
        owner[fut.key] = c
        ac.add(fut)
        return True

    comp_s = loop_s = 0.0
    total = sum(ranges[c][1] - ranges[c][0] for c in todo)
    t0 = time.perf_counter()
    with Progress(total, "campaign", enabled=progress, eta=True) as bar:
        for _ in range(window):
            if not submit():
                break
        for fut in ac:
            c = owner.pop(fut.key)
            r = fut.result()
            lo, hi = ranges[c]
            cols = {k: v[lo:hi] for k, v in table.items()}
            cols.update(r["columns"])
            store.write_part(c, cols)
            comp_s += r["seconds"]
            loop_s += r["loop_seconds"]
            bar.update(hi - lo, f"chunk {c}")
            fut.release()
            submit()
    return comp_s, loop_s, time.perf_counter() - t0
