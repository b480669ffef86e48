"""Run an experiment preset end to end: config layers, the run grid, the workers, the report folder.

What ``mua-nbv experiment`` does, as a library call: ``run_preset(ExperimentRequest(...))``. Config
layers, later wins: the preset's base, the user's TOML tables (an ``[experiment]`` table replaces the
preset's grid, see ``sim.experiments.customize``), then the request's flags.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sim.errors import SimConfigError

if TYPE_CHECKING:
    from sim.executors import ExecutorConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ExperimentRequest:
    """One experiment run. ``None`` leaves the preset's (or the config file's) value."""

    preset: str
    tables: Mapping[str, Any] = field(default_factory=dict)  # user TOML tables (sim and [experiment])
    seeds: int | None = None
    iterations: int | None = None
    target: str | None = None
    trajectory: str | None = None
    methods: Sequence[str] | None = None
    out: Path | None = None  # default: reports/<preset>
    workers: int | None = None  # default 2 (or the [experiment] table's)
    executor: str | None = None  # local (default) or dask (see sim.executors)
    scheduler: str | None = None  # dask: an existing scheduler's address; None starts a LocalCluster
    progress: bool = True


@dataclass(frozen=True)
class ExperimentOutcome:
    """Where the report went, how many runs there were, and which of them failed."""

    out: Path
    runs: int
    failures: list[Any]

    @property
    def table_path(self) -> Path:
        return self.out / "table.md"


def _flag_tables(req: ExperimentRequest) -> dict[str, dict[str, Any]]:
    flags: dict[str, dict[str, Any]] = {}
    if req.iterations is not None:
        flags.setdefault("episode", {})["iterations"] = req.iterations
    if req.target is not None:
        flags.setdefault("sim", {})["target"] = req.target
    if req.trajectory is not None:
        if req.trajectory.lower().endswith(".csv"):  # a recorded track (absolute: workers may run elsewhere)
            path = str(Path(req.trajectory).expanduser().resolve())
            flags.setdefault("trajectory", {}).update(kind="csv", csv_path=path)
        else:
            flags.setdefault("trajectory", {}).update(kind=req.trajectory, csv_path="")
    return flags


def _check_tracks(configs: Sequence[Mapping[str, Any]]) -> None:
    """Read every csv track the runs use, on each run's time range: a malformed or short file is one
    line now, not a failure in every run."""
    from sim.track_csv import load_track
    from sim.trajectories import episode_time_range

    seen: set[tuple[str, float, float]] = set()
    for c in configs:
        if c["trajectory"]["kind"] != "csv":
            continue
        ep = c["episode"]
        t_range = episode_time_range(
            int(ep["bootstrap_measurements"]), int(ep["iterations"]), float(ep["dt_s"])
        )
        key = (str(c["trajectory"]["csv_path"]), *t_range)
        if key not in seen:
            seen.add(key)
            load_track(key[0], t_range)


def _executor(req: ExperimentRequest, run_on: dict[str, Any]) -> ExecutorConfig:
    """The ``sim.executors.ExecutorConfig`` of the config's ``[executor]`` table (``run_on``: kind,
    scheduler, workers) with the request's flags over it; a scheduler alone means Dask."""
    from sim.executors import ExecutorConfig  # imported when used: it pulls in the executors

    for key, flag in (("kind", req.executor), ("scheduler", req.scheduler), ("workers", req.workers)):
        if flag is not None:
            run_on[key] = flag
    if run_on.get("scheduler") and "kind" not in run_on:
        run_on["kind"] = "dask"
    return ExecutorConfig(**run_on)


def run_preset(req: ExperimentRequest, announce: Callable[[str], None] | None = None) -> ExperimentOutcome:
    """Run every episode of the request and write its report folder (``sim.report.write_report``).

    ``announce`` gets one line (runs, workers, folder) once the grid is known, before any run starts.

    A bad preset, table, method or target is a one-line ``SimError``/``ConfigFileError`` before any
    worker starts; a run that fails while running is recorded in the outcome and the report.
    """
    from sim.executors import pop_executor_table
    from sim.experiments import base_config, customize, plan_runs, run_experiment
    from sim.meshes import resolve_target
    from sim.presets import PRESETS
    from sim.report import write_report
    from sim.runs import FailedRun

    exp = PRESETS.get(req.preset)
    if exp is None:
        raise SimConfigError(f"unknown preset {req.preset!r} (known: {', '.join(PRESETS)})")
    user = {k: v for k, v in req.tables.items()}
    grid = dict(user.pop("experiment", {}))
    executor = _executor(req, pop_executor_table(grid))
    if grid:
        exp = customize(exp, grid)
    for table, values in _flag_tables(req).items():
        user[table] = {**user.get(table, {}), **values}
    base = base_config(exp, user)
    methods = list(req.methods) if req.methods else None
    runs = plan_runs(exp, base, seeds=req.seeds, methods=methods)
    for target in sorted({str(r.config["sim"]["target"]) for r in runs}):
        resolve_target(target)  # a bad target is one line now, not a failure in every run
    _check_tracks([r.config for r in runs])
    out = req.out or Path("reports") / exp.name
    where = executor.scheduler or f"{executor.workers} worker(s)"
    (announce or log.info)(f"{exp.name}: {len(runs)} runs, {executor.kind} executor on {where} -> {out}")
    outcomes = run_experiment(
        runs,
        workers=executor.workers,
        progress=req.progress,
        executor=executor.kind,
        scheduler=executor.scheduler,
    )
    failures = [r for r in outcomes if isinstance(r, FailedRun)]
    results = [r for r in outcomes if not isinstance(r, FailedRun)]
    write_report(
        out,
        results,
        base,
        experiment={
            **exp.describe(),
            "seeds": len({r.seed for r in runs}),
            "methods": list(methods or exp.methods),
        },
        failures=failures,
    )
    return ExperimentOutcome(out=out, runs=len(runs), failures=failures)
