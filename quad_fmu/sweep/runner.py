"""Running a sweep: batches of runs on dask.distributed workers (or in this process),
each worker loading the FMUs once, rows written as batches finish.

- :func:`fmu_paths`: the two FMUs of a kind ("native": the C FMUs in
  ``build/native/``, the default; "python": the pythonfmu ones in ``build/``; the
  same variables, nothing else changes), built if missing or stale.
- :func:`run_batch`: what a worker executes: several runs, one row each; the
  worker's :class:`~quad_fmu.fmi.master.CoSimulation` is cached per FMU pair for
  the life of the worker process (:func:`cached_cosimulation`) and reset by
  every ``run``; a failing run is a row with its error text.
- :func:`plan_batches`: the runs cut into tasks, the last ones smaller on several
  workers (the workers finish together).
- :func:`run_sweep`: plan, skip what is done (``resume``), batch, submit to a
  ``LocalCluster`` (one worker process a core, one thread each), or to the
  cluster at ``scheduler``, or run serially here (``workers=0``), append rows
  per finished batch (:class:`quad_fmu.sweep.results.ResultStore`), and time it.
"""
from __future__ import annotations

import atexit
import math
import os
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..metrics import run_summary
from ..records import RunResult
from .results import ResultStore, flatten
from .spec import Run, SweepSpec

#: Aimed-for work per task [s]: dask's few milliseconds per task stay far below 5 %.
TASK_SECONDS = 0.5
#: Estimated cost of one communication step [s] (in process, through the pythonfmu FMUs;
#: measured on a 2-core machine: about 0.35 ms and 1 ms).
STEP_COST = {"in-process": 0.0004, "fmu": 0.001}
#: The plant's refusal of a step whose state overflowed (quad_fmu.plant, in process and
#: in the plant FMU's log): such an error row counts as lost.
OVERFLOW = "overflowed over the step"
#: Tasks a worker should get at least (load balance, checkpoint granularity).
TASKS_PER_WORKER = 8


def fmu_paths(kind: str = "native", fmu_dir=None) -> tuple[Path, Path]:
    """The plant and controller FMUs of a kind under the build folder ``fmu_dir``
    (``build`` if None), built if missing or stale; absolute (workers load them by
    path: on a remote cluster the same path must exist there)."""
    from ..fmi.build import ensure
    plant, ctrl = ensure(Path("build" if fmu_dir is None else fmu_dir), kind,
                         lambda msg: print(msg, file=sys.stderr))
    return plant.resolve(), ctrl.resolve()


# --- on the worker -------------------------------------------------------------------

_COSIMS: dict = {}


def cached_cosimulation(plant_fmu, controller_fmu):
    """This process's CoSimulation of the FMU pair, loaded on first use."""
    key = (str(plant_fmu), str(controller_fmu))
    cs = _COSIMS.get(key)
    if cs is None:
        from ..fmi.master import CoSimulation
        cs = _COSIMS[key] = CoSimulation(*key)
    return cs


def drop_cosimulation(plant_fmu, controller_fmu) -> None:
    """Close and forget the cached pair (after an FMU error: the next run reloads)."""
    cs = _COSIMS.pop((str(plant_fmu), str(controller_fmu)), None)
    if cs is not None:
        try:
            cs.close()
        except Exception:
            pass


@atexit.register
def close_cosimulations() -> None:
    for key in list(_COSIMS):
        drop_cosimulation(*key)


def _controller(kind: str, sc):
    return None if kind == "RHC" else sc.make_baseline(kind)


def run_one(spec: SweepSpec, run: Run, fmus: tuple | None) -> dict:
    """One run as a row: parameters, the kept metrics, lost, times, error text."""
    row = {"index": run.index, "run_id": run.run_id}
    if spec.random:
        row["sample"] = run.sample
    row.update(run.values)
    start = time.perf_counter()
    try:
        sc, kind = spec.scenario_for(run.values)
        if fmus is None:
            t = time.perf_counter()
            result = sc.simulate(_controller(kind, sc))
            wall = time.perf_counter() - t
            info = RunResult(result, sc.algorithm, len(result) - 1, wall, sc.delta, sc)
        else:
            try:
                cr = cached_cosimulation(*fmus).run(sc, progress=False)
            except Exception:
                drop_cosimulation(*fmus)
                raise
            result, info = cr.result, cr
        flat = flatten(run_summary(result, sc, info))
        n = round(sc.stop / sc.delta)
        row.update({k: flat.get(k) for k in spec.metrics})
        row.update(status="ok", error="", lost=bool(flat["diverged"]),
                   stopped_early=bool(info.steps < n))
    except Exception as exc:
        text = f"{type(exc).__name__}: {exc}"
        row.update({k: None for k in spec.metrics})
        # the plant refusing a step because the state overflowed: the vehicle is lost
        overflow = OVERFLOW in text
        row.update(status="error", error=text, lost=True if overflow else None,
                   stopped_early=True if overflow else None)
    row["run_time_s"] = time.perf_counter() - start
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


def _rss_mb() -> float:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def run_batch(spec: SweepSpec, runs: list[Run], fmus: tuple | None) -> tuple[list, dict]:
    """A task: the rows of several runs, and how long the worker was busy."""
    start = time.perf_counter()
    rows = [run_one(spec, r, fmus) for r in runs]
    return rows, {"worker": f"{socket.gethostname()}:{os.getpid()}",
                  "busy_s": time.perf_counter() - start, "rss_mb": _rss_mb(),
                  "runs": len(runs)}


# --- on the client -------------------------------------------------------------------

def batch_size(spec: SweepSpec, n_runs: int, workers: int) -> int:
    """Runs per task: about TASK_SECONDS of work, yet TASKS_PER_WORKER tasks a worker."""
    if spec.batch_size is not None:
        return spec.batch_size
    sc = spec.base
    est = round(sc.stop / sc.delta) * STEP_COST["in-process" if spec.in_process else "fmu"]
    by_time = max(1, math.ceil(TASK_SECONDS / est))
    by_balance = max(1, math.ceil(n_runs / (TASKS_PER_WORKER * max(workers, 1))))
    return min(by_time, by_balance)


def plan_batches(runs: list, size: int, workers: int, taper: bool = True) -> list[list]:
    """The runs, in order, cut into tasks of ``size`` runs; with more than one worker
    and ``taper``, the last tasks get smaller (guided self-scheduling: no task holds more
    than 1 / (2 workers) of the runs not yet planned, so a worker that takes the last
    big task is not left running it alone while the others wait). The tasks run in
    the order they are submitted."""
    out, i = [], 0
    while i < len(runs):
        n = size
        if taper and workers > 1:
            n = min(size, max(1, math.ceil((len(runs) - i) / (2 * workers))))
        out.append(runs[i:i + n])
        i += n
    return out


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did."""

    out_dir: Path
    planned: int
    skipped: int
    ran: int
    errors: int
    lost: int
    elapsed_s: float
    busy_s: float
    workers: int
    batch_size: int
    tasks: int
    rss_mb: dict
    interrupted: bool = False

    @property
    def runs_per_s(self) -> float:
        return self.ran / self.elapsed_s if self.elapsed_s > 0 else math.nan

    @property
    def overhead_fraction(self) -> float:
        """Share of the workers' time not spent in runs (scheduling, transfer, idle tail)."""
        cap = self.elapsed_s * self.workers
        return 1.0 - self.busy_s / cap if cap > 0 and self.ran else math.nan

    @property
    def overhead_per_run_ms(self) -> float:
        return 1e3 * (self.elapsed_s * self.workers - self.busy_s) / self.ran \
            if self.ran else math.nan

    def as_dict(self) -> dict:
        d = {k: (str(v) if isinstance(v, Path) else v) for k, v in self.__dict__.items()}
        d.update(runs_per_s=self.runs_per_s, overhead_fraction=self.overhead_fraction,
                 overhead_per_run_ms=self.overhead_per_run_ms)
        return d


def _outcome(future, batch: list[Run], spec: SweepSpec) -> tuple[list, dict]:
    """A finished task's rows; a task that failed as a whole (its worker died, e.g. in a
    crashing FMU, more often than dask retries) gives a row with the error per run."""
    try:
        return future.result()
    except Exception as exc:
        rows = []
        for r in batch:
            row = {"index": r.index, "run_id": r.run_id, **r.values,
                   **{k: None for k in spec.metrics}, "status": "error",
                   "error": f"{type(exc).__name__}: {exc}", "lost": None,
                   "stopped_early": None, "run_time_s": None, "worker": ""}
            if spec.random:
                row["sample"] = r.sample
            rows.append(row)
        return rows, {"worker": "", "busy_s": 0.0, "rss_mb": math.nan, "runs": len(batch)}


def local_cluster(n_workers: int):
    """A LocalCluster of n worker processes, one thread each, no dashboard; its HTTP
    endpoints (health, metrics) on a free port, not 8787 (the machine may be shared)."""
    from distributed import LocalCluster
    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                        dashboard_address=None, scheduler_kwargs={"dashboard_address": ":0"},
                        silence_logs=40)


def _progress(total: int, show: bool | None):
    from tqdm import tqdm
    disable = (not sys.stderr.isatty()) if show is None else not show
    return tqdm(total=total, unit="run", disable=disable, file=sys.stderr, smoothing=0.1)


@dataclass
class _Tally:
    """What the finished tasks of a sweep add up to."""

    ran: int = 0
    errors: int = 0
    lost: int = 0
    busy: float = 0.0
    rss: dict = field(default_factory=dict)

    def add(self, rows: list, info: dict) -> None:
        """Count a finished task: its rows, errors and lost runs, the worker's busy time
        and memory."""
        self.busy += info["busy_s"]
        if info["worker"]:
            self.rss.setdefault(info["worker"], []).append(info["rss_mb"])
        self.ran += len(rows)
        self.errors += sum(r["status"] == "error" for r in rows)
        self.lost += sum(bool(r["lost"]) for r in rows)


def _new_client(scheduler: str | None, workers: int | None):
    """A Client of the cluster at ``scheduler``, or of a new LocalCluster of ``workers``
    processes (default: the cores of this machine)."""
    from distributed import Client
    if scheduler is not None:
        return Client(scheduler)
    n = workers or os.cpu_count() or 1
    return Client(local_cluster(n))


def _close_client(own) -> None:
    """Close a client made by :func:`run_sweep`, and its cluster if it has one."""
    cluster = getattr(own, "cluster", None)
    own.close()
    if cluster is not None:
        cluster.close()


def _run_batches(spec: SweepSpec, batches: list[list], fmus: tuple | None, client,
                 store: ResultStore, tally: _Tally, bar) -> bool:
    """Run the tasks (serially here if ``client`` is None, else submitted to it), append
    the rows of each finished one to ``store`` and count it in ``tally``; True if
    interrupted (KeyboardInterrupt). Closes the progress ``bar``."""
    try:
        if client is None:
            results = (run_batch(spec, b, fmus) for b in batches)
        else:
            from distributed import as_completed
            futures = {client.submit(run_batch, spec, b, fmus, pure=False): b
                       for b in batches}
            results = (_outcome(f, futures[f], spec) for f in as_completed(futures))
        for rows, info in results:
            store.append(rows)
            tally.add(rows, info)
            bar.update(len(rows))
    except KeyboardInterrupt:
        return True
    finally:
        bar.close()
    return False


def run_sweep(spec: SweepSpec, out_dir, *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, fmu_dir=None,
              limit: int | None = None, progress: bool | None = None,
              client=None) -> SweepOutcome:
    """Run a checked spec; rows go to ``out_dir`` (results.parquet, results.csv).

    Parameters
    ----------
    workers : int, optional
        LocalCluster worker processes (one thread each); default: the cores of this
        machine; 0: serially in this process, no dask.
    scheduler : str, optional
        ``tcp://host:port`` of a running dask scheduler (its workers need quad_fmu
        and, through the FMUs, the same FMU paths).
    resume : bool
        Keep the rows in ``out_dir`` and run only the missing runs.
    limit : int, optional
        Run at most this many of the missing runs (then stop, as if interrupted).
    client : distributed.Client, optional
        Use this client (tests, benches) instead of making one.
    """
    runs = spec.runs()
    fmus = None if spec.in_process else fmu_paths(spec.fmus, fmu_dir)
    store = ResultStore(out_dir, spec, resume=resume)
    done = store.done_ids()
    todo = [r for r in runs if r.run_id not in done]
    skipped = len(runs) - len(todo)
    if limit is not None:
        todo = todo[:limit]
    own = None
    n_workers = 1
    tally = _Tally()
    tasks = 0
    size = 1
    start = time.perf_counter()
    try:
        if todo and (client is not None or scheduler is not None or workers != 0):
            from ..fmi.errors import require
            require("distributed", "sweep", "quad-fmu sweep on dask")
            if client is None:
                own = client = _new_client(scheduler, workers)
            n_workers = max(1, len(client.scheduler_info()["workers"]))
        size = batch_size(spec, len(todo), n_workers)
        batches = plan_batches(todo, size, n_workers, taper=spec.batch_size is None)
        tasks = len(batches)
        bar = _progress(len(todo), progress)
        start = time.perf_counter()
        interrupted = _run_batches(spec, batches, fmus, client, store, tally, bar)
        elapsed = time.perf_counter() - start
    finally:
        if own is not None:
            _close_client(own)
        if client is None:
            close_cosimulations()
    stopped = limit is not None and skipped + tally.ran < len(runs)
    outcome = SweepOutcome(Path(out_dir), len(runs), skipped, tally.ran, tally.errors,
                           tally.lost, elapsed, tally.busy, n_workers, size, tasks,
                           tally.rss, interrupted or stopped)
    store.finish(runs, outcome.as_dict())
    return outcome
