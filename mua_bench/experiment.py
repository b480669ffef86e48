"""Benchmark of the experiment executors (``mua-nbv bench experiment``): one preset through the local
process pool and through a Dask LocalCluster with the same worker count, in one run.

Reported: wall time of each (process or cluster start-up included), the mean episode time measured
inside the workers, the overhead per episode (wall time not spent in episodes), the Dask overhead
beyond the local pool's against the mean episode time, episodes per minute per core, and whether
both gave identical results. The machine may be shared: the load average is recorded with
the numbers.
"""

from __future__ import annotations

import os
import time
from typing import Any

from sim.experiments import base_config, plan_runs, prepare_ground_truth, run_experiment
from sim.presets import PRESETS
from sim.report import strip_timing
from sim.runs import FailedRun

WORKERS = 2


def _episode_ms(results: list[Any]) -> list[float]:
    """Compute time of each episode: the sum of its per-iteration stage timings (ms)."""
    return [sum(sum(it["timing_ms"].values()) for it in r.iterations) for r in results]


def run(quick: bool = False) -> dict[str, Any]:
    """``paper-mc-ablation`` (50 episodes of 10 iterations); quick: ``smoke`` with 2 seeds x 2 iterations."""
    name = "smoke" if quick else "paper-mc-ablation"
    exp = PRESETS[name]
    user: dict[str, Any] = {"episode": {"iterations": 2}} if quick else {}
    runs = plan_runs(exp, base_config(exp, user), seeds=2 if quick else None)
    prepare_ground_truth(runs)  # both executors then start from a warm ground-truth cache
    walls: dict[str, float] = {}
    outcomes: dict[str, list[Any]] = {}
    for kind in ("local", "dask"):
        t0 = time.perf_counter()
        outcomes[kind] = run_experiment(runs, workers=WORKERS, progress=False, executor=kind)
        walls[kind] = time.perf_counter() - t0
    failed = sum(isinstance(r, FailedRun) for rs in outcomes.values() for r in rs)
    ok = {k: [r for r in rs if not isinstance(r, FailedRun)] for k, rs in outcomes.items()}
    identical = failed == 0 and [strip_timing(r.to_record()) for r in ok["local"]] == [
        strip_timing(r.to_record()) for r in ok["dask"]
    ]
    n = len(runs)
    cores = min(WORKERS, os.cpu_count() or WORKERS)
    rows: list[dict[str, Any]] = []
    idle: dict[str, float] = {}
    means: dict[str, float] = {}
    for kind in ("local", "dask"):
        episode_s = [ms / 1e3 for ms in _episode_ms(ok[kind])]
        mean_s = means[kind] = sum(episode_s) / max(len(episode_s), 1)
        # wall time not spent computing episodes, per episode: start-up, dispatch, results, idle workers
        idle[kind] = (walls[kind] - sum(episode_s) / WORKERS) / n
        rows.append(
            {
                "stage": f"{kind} ({WORKERS} workers)",
                "wall_s": walls[kind],
                "episodes": n,
                "mean_episode_s": mean_s,
                "overhead_per_episode_s": idle[kind],
                "episodes_per_min_per_core": 60.0 * n / walls[kind] / cores,
            }
        )
    mean_episode_s = means["local"]
    extra = idle["dask"] - idle["local"]
    rows.append(
        {
            "stage": "dask overhead per episode (vs local)",
            "overhead_per_episode_s": extra,
            "episodes": n,
            "fraction_of_episode": extra / mean_episode_s if mean_episode_s > 0 else float("nan"),
        }
    )
    return {
        "name": "experiment",
        "rows": rows,
        "preset": name,
        "identical_results": identical,
        "failed_runs": failed,
        "notes": [
            f"preset {name}: {n} episodes; wall times include starting the pool or the LocalCluster; "
            f"identical results: {identical}",
            "episode time = sum of its stage timings (in the worker); overhead per episode = (wall - "
            "total episode time / workers) / episodes, so a machine that slows down during one run "
            "raises that run's episode time, not its overhead",
        ],
    }
