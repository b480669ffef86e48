"""Executors: the local pool survives a dying worker; Dask (a real 2-worker LocalCluster) gives the
same episodes as the local pool; failures name their run and lose nothing else."""

from __future__ import annotations

from pathlib import Path

import pytest
from executor_work import malloc_tuned, square_or_die, square_or_raise

from mua_config import ConfigFileError
from sim.errors import SimConfigError
from sim.executors import ExecutorConfig, execute, pop_executor_table
from sim.experiments import base_config, plan_runs, run_experiment
from sim.presets import PRESETS
from sim.report import strip_timing
from sim.runs import FailedRun, RunSpec

pytestmark = pytest.mark.timeout(300)


def _specs(n: int) -> list[RunSpec]:
    return [RunSpec(i, "s", "m", i, {}) for i in range(n)]


def test_local_pool_reports_a_dying_worker_and_keeps_the_rest() -> None:
    out = execute(_specs(5), ExecutorConfig("local", workers=2), fn=square_or_die)
    assert sorted(out) == [0, 1, 2, 3, 4]
    dead = out[1]
    assert isinstance(dead, FailedRun) and dead.run == 1 and "BrokenProcessPool" in dead.error
    for i in (0, 2, 3, 4):
        assert out[i]["value"] == i * i


def test_dask_raising_task_is_reported_with_its_run() -> None:
    ticks: list[int] = []
    out = execute(
        _specs(4), ExecutorConfig("dask", workers=2), fn=square_or_raise, tick=lambda s: ticks.append(s.index)
    )
    assert isinstance(out[1], FailedRun) and "boom in seed 1" in out[1].error and out[1].seed == 1
    assert [out[i]["value"] for i in (0, 2, 3)] == [0, 4, 9]
    assert sorted(ticks) == [0, 1, 2, 3]


def test_dask_worker_killed_by_its_task_fails_that_run_only() -> None:
    import dask

    # the scheduler lives in this process (LocalCluster): one retry, then KilledWorker
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        out = execute(_specs(4), ExecutorConfig("dask", workers=2), fn=square_or_die)
    assert isinstance(out[1], FailedRun) and out[1].seed == 1 and "KilledWorker" in out[1].error
    assert [out[i]["value"] for i in (0, 2, 3)] == [0, 4, 9]


def test_dask_tasks_run_with_tuned_malloc() -> None:
    from sim.worker_memory import tune_malloc

    assert tune_malloc() is True  # glibc here; the thresholds are set once per process
    out = execute(_specs(2), ExecutorConfig("dask", workers=1), fn=malloc_tuned)
    assert out[0]["tuned"] is True and out[1]["tuned"] is True


def test_dask_and_local_pool_give_identical_episodes(tmp_path: Path) -> None:
    exp = PRESETS["smoke"]
    base = base_config(exp, {"sim": {"cache_dir": str(tmp_path / "cache")}, "episode": {"iterations": 2}})
    runs = plan_runs(exp, base, seeds=2)
    local = run_experiment(runs, workers=2, progress=False)
    dask = run_experiment(runs, workers=2, progress=False, executor="dask")
    assert not any(isinstance(r, FailedRun) for r in local + dask)
    a = [strip_timing(r.to_record()) for r in local]
    b = [strip_timing(r.to_record()) for r in dask]
    assert [(r["method"], r["seed"]) for r in b] == [(s.method, s.seed) for s in runs]
    assert a == b


def test_executor_config_validation() -> None:
    with pytest.raises(SimConfigError, match="executor"):
        ExecutorConfig("slurm")
    with pytest.raises(SimConfigError, match="workers"):
        ExecutorConfig("local", workers=0)
    with pytest.raises(SimConfigError, match="scheduler"):
        ExecutorConfig("local", scheduler="tcp://127.0.0.1:8786")
    table = {"executor": "dask", "scheduler": "tcp://h:1", "workers": 3, "seeds": 2}
    assert pop_executor_table(table) == {"kind": "dask", "scheduler": "tcp://h:1", "workers": 3}
    assert table == {"seeds": 2}
    for bad in ({"executor": "ray"}, {"workers": "2"}, {"scheduler": 5}):
        with pytest.raises(ConfigFileError, match="experiment"):
            pop_executor_table(dict(bad))


@pytest.mark.system
def test_cli_refuses_a_bad_executor_in_one_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    bad = tmp_path / "bad.toml"
    bad.write_text('[experiment]\nexecutor = "ray"\n')
    for extra in (["--config", str(bad)], ["--executor", "local", "--scheduler", "tcp://127.0.0.1:1"]):
        cmd = [sys.executable, "-m", "bridge", "experiment", "--preset", "smoke", "--no-progress", *extra]
        proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, proc.stderr[-1000:]
        last = proc.stderr.strip().splitlines()[-1]
        assert last.startswith("mua-nbv experiment:") and ("executor" in last or "scheduler" in last)
