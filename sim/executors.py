"""Where experiment episodes run: this process, a local process pool, or a Dask cluster.

Every executor calls one work function per run (``fn(spec) -> (spec.index, result)``, by default
``sim.runs.run_one_safely``) and returns the results keyed by run index; a run that cannot
finish comes back as a ``FailedRun`` naming its run id and loses nothing else.

- ``local``: ``concurrent.futures.ProcessPoolExecutor`` with ``spawn`` workers (pybullet and Zenoh do
  not survive fork). At most ``workers`` runs are in flight, so when a worker process dies (out of
  memory, a native crash) the pool breaks with exactly those runs suspect: each is retried alone in a
  fresh one-worker pool, and the one that kills that pool too is reported failed. (A
  ``multiprocessing.Pool`` hangs forever in that case.)
- ``dask``: each run is one task (``pure=False``: equal specs are distinct episodes) on an existing
  cluster (``scheduler`` address) or on a ``LocalCluster`` of ``workers`` single-threaded processes
  started here. Workers need only the installed package: results come back through the futures.
"""

from __future__ import annotations

import logging
import os
import tempfile
import uuid
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any

from mua_config import ConfigFileError
from sim.errors import SimConfigError
from sim.runs import FailedRun, RunSpec, run_one_safely
from sim.worker_memory import with_tuned_malloc

log = logging.getLogger(__name__)

EXECUTORS = ("local", "dask")
WorkFn = Callable[[RunSpec], tuple[int, Any]]
Tick = Callable[[RunSpec], None]


@dataclass(frozen=True)
class ExecutorConfig:
    """``kind`` local|dask, ``scheduler`` (dask: an address such as ``tcp://host:8786``; None starts a
    LocalCluster here) and ``workers`` (local processes, or LocalCluster workers)."""

    kind: str = "local"
    scheduler: str | None = None
    workers: int = 2

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise SimConfigError(f"executor: expected one of {list(EXECUTORS)}, got {self.kind!r}")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1:
            raise SimConfigError(f"workers: must be an integer >= 1, got {self.workers!r}")
        if self.scheduler is not None and self.kind != "dask":
            raise SimConfigError("scheduler: only meaningful with executor = 'dask'")


EXECUTOR_KEYS = ("executor", "scheduler", "workers")


def pop_executor_table(table: dict[str, Any]) -> dict[str, Any]:
    """Remove and validate the executor keys of an ``[experiment]`` table (``executor``, ``scheduler``,
    ``workers``); the rest of the table is the grid (``sim.experiments.customize``)."""
    out: dict[str, Any] = {}
    for key in EXECUTOR_KEYS:
        if key not in table:
            continue
        value = table.pop(key)
        if key == "workers" and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ConfigFileError(f"experiment.workers: expected an integer >= 1, got {value!r}")
        if key != "workers" and not isinstance(value, str):
            raise ConfigFileError(f"experiment.{key}: expected a string, got {value!r}")
        if key == "executor" and value not in EXECUTORS:
            raise ConfigFileError(f"experiment.executor: expected one of {list(EXECUTORS)}, got {value!r}")
        out["kind" if key == "executor" else key] = value
    return out


@contextmanager
def single_threaded_children() -> Iterator[None]:
    """Children inherit one-thread BLAS: two workers on two cores must not oversubscribe them. Restores
    the parent's values afterwards (Dask workers leave theirs set in ``os.environ``)."""
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    saved = {n: os.environ.get(n) for n in names}
    for n in names:
        os.environ.setdefault(n, "1")
    try:
        yield
    finally:
        for n, v in saved.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


def failed(spec: RunSpec, error: str, tb: str = "") -> FailedRun:
    log.error("run %d (%s, %s, seed %d) failed: %s", spec.index, spec.setting, spec.method, spec.seed, error)
    return FailedRun(spec.index, spec.setting, spec.method, spec.seed, error, tb)


def run_in_process(runs: Sequence[RunSpec], fn: WorkFn, tick: Tick) -> dict[int, Any]:
    out: dict[int, Any] = {}
    for spec in runs:
        index, result = fn(spec)
        out[index] = result
        tick(spec)
    return out


def _pool_pass(
    runs: Sequence[RunSpec], fn: WorkFn, workers: int, out: dict[int, Any], tick: Tick
) -> tuple[list[RunSpec], list[RunSpec]]:
    """Run ``runs`` in one pool until done or broken: ``(suspects, not started)`` after a break."""
    queue = deque(runs)
    inflight: dict[Future[tuple[int, Any]], RunSpec] = {}
    broken = False
    import multiprocessing as mp

    with ProcessPoolExecutor(max_workers=min(workers, len(runs)), mp_context=mp.get_context("spawn")) as pool:
        while (queue or inflight) and not broken:
            while queue and len(inflight) < workers:
                spec = queue.popleft()
                inflight[pool.submit(fn, spec)] = spec
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for fut in done:
                spec = inflight.pop(fut)
                try:
                    index, result = fut.result()
                except BrokenProcessPool:
                    inflight[fut] = spec  # suspect with the others still in flight
                    broken = True
                    continue
                except Exception as exc:  # e.g. a result that cannot be pickled: this run only
                    index, result = spec.index, failed(spec, f"{type(exc).__name__}: {exc}")
                out[index] = result
                tick(spec)
    return list(inflight.values()), list(queue)


def run_local_pool(runs: Sequence[RunSpec], fn: WorkFn, workers: int, tick: Tick) -> dict[int, Any]:
    """``runs`` over ``workers`` spawned processes; a dying worker fails only the run it was running."""
    out: dict[int, Any] = {}
    todo = list(runs)
    while todo:
        suspects, todo = _pool_pass(todo, fn, workers, out, tick)
        if suspects:
            log.warning("a worker process died; retrying the %d run(s) it may have held alone", len(suspects))
        for spec in suspects:
            again, _ = _pool_pass([spec], fn, 1, out, tick)
            if again:
                out[spec.index] = failed(spec, "BrokenProcessPool: the worker process running it died")
                tick(spec)
    return out


def run_dask(
    runs: Sequence[RunSpec], fn: WorkFn, scheduler: str | None, workers: int, tick: Tick
) -> dict[int, Any]:
    """``runs`` as Dask tasks on ``scheduler`` (or on a LocalCluster of ``workers`` processes).

    A worker that dies takes the scheduler's suspicion to every task it held, so an innocent run queued
    beside a crashing one can end in ``KilledWorker`` too: such runs are retried one at a time, and only
    a run that kills its worker alone is reported failed (as the local pool does)."""
    from mua_config.extras import require_extra

    require_extra("dask", "executor 'dask'")
    from distributed import Client, LocalCluster

    out: dict[int, Any] = {}
    with ExitStack() as stack:
        if scheduler:
            client = stack.enter_context(Client(scheduler, timeout="20s"))
        else:
            scratch = stack.enter_context(tempfile.TemporaryDirectory(prefix="mua-nbv-dask-"))
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address="127.0.0.1:0",
                    local_directory=scratch,
                    silence_logs=logging.WARNING,
                )
            )
            client = stack.enter_context(Client(cluster))
        killed = _dask_pass(client, runs, fn, out, tick, retry_killed=True)
        if killed:
            log.warning("a dask worker died; retrying the %d run(s) it held, one at a time", len(killed))
        for spec in killed:
            _dask_pass(client, [spec], fn, out, tick, retry_killed=False)
    return out


def _dask_pass(
    client: Any, runs: Sequence[RunSpec], fn: WorkFn, out: dict[int, Any], tick: Tick, retry_killed: bool
) -> list[RunSpec]:
    """Submit ``runs`` and collect them into ``out``; with ``retry_killed`` the runs lost with a worker
    (``KilledWorker``, or a result gone with its worker) are returned for a retry instead."""
    from distributed import as_completed

    tag = uuid.uuid4().hex[:8]
    # with_tuned_malloc: the nanny's MALLOC_TRIM_THRESHOLD_ slows numpy-heavy episodes (sim.worker_memory)
    futures: dict[Any, RunSpec] = {
        client.submit(with_tuned_malloc, fn, spec, pure=False, key=f"mua-nbv-{spec.index}-{tag}"): spec
        for spec in runs
    }
    killed: list[RunSpec] = []
    for fut in as_completed(list(futures)):
        spec = futures.pop(fut)
        if fut.status == "finished":
            index, result = fut.result()
        else:  # the task raised, its workers kept dying (KilledWorker), or its result died with one
            error = fut.exception() if fut.status == "error" else None
            fut.release()
            if retry_killed and (error is None or type(error).__name__ == "KilledWorker"):
                killed.append(spec)
                continue
            reason = f"{type(error).__name__}: {error}" if error is not None else f"task {fut.status}"
            index, result = spec.index, failed(spec, reason)
        out[index] = result
        fut.release()  # a finished future kept alive would be recomputed if its worker goes
        tick(spec)
    return killed


def execute(
    runs: Sequence[RunSpec],
    config: ExecutorConfig,
    *,
    fn: WorkFn = run_one_safely,
    tick: Tick | None = None,
) -> dict[int, Any]:
    """Run every spec with the configured executor; results keyed by ``spec.index``."""
    step: Tick = tick or (lambda spec: None)
    if config.kind == "dask":
        with single_threaded_children():
            return run_dask(runs, fn, config.scheduler, config.workers, step)
    if config.workers == 1 or len(runs) == 1:
        return run_in_process(runs, fn, step)
    with single_threaded_children():
        return run_local_pool(runs, fn, config.workers, step)


def in_run_order(runs: Sequence[RunSpec], results: Mapping[int, Any]) -> list[Any]:
    return [results[spec.index] for spec in runs]
