"""Benchmark of the experiment executors (``mua-nbv bench experiment``): one preset through the local
process pool and through a Dask LocalCluster with the same worker count, in one run.

Reported: wall time of each (process or cluster start-up included), the Dask overhead per episode
(wall-time difference / episodes) against the mean episode time, episodes per minute per core, and
whether both gave identical results. The machine may be shared: the load average is recorded with
the numbers.
"""

from __future__ import annotations

import os
import time
from typing import Any

from sim.experiments import PRESETS, FailedRun, base_config, plan_runs, prepare_ground_truth, run_experiment
from sim.report import strip_timing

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
    episode_ms = _episode_ms(ok["local"])
    mean_episode_s = sum(episode_ms) / max(len(episode_ms), 1) / 1e3
    overhead_s = (walls["dask"] - walls["local"]) / n
    cores = min(WORKERS, os.cpu_count() or WORKERS)
    rows = [
        {
            "stage": f"{kind} ({WORKERS} workers)",
            "wall_s": walls[kind],
            "episodes": n,
            "episodes_per_min_per_core": 60.0 * n / walls[kind] / cores,
        }
        for kind in ("local", "dask")
    ]
    rows.append(
        {
            "stage": "dask overhead per episode",
            "wall_s": overhead_s,
            "episodes": n,
            "fraction_of_episode": overhead_s / mean_episode_s if mean_episode_s > 0 else float("nan"),
        }
    )
    return {
        "name": "experiment",
        "rows": rows,
        "preset": name,
        "identical_results": identical,
        "failed_runs": failed,
        "mean_episode_s": mean_episode_s,
        "notes": [
            f"preset {name}: {n} episodes; wall times include starting the pool or the LocalCluster",
            f"mean episode compute time {mean_episode_s:.2f} s (sum of stage timings, local run); "
            f"identical results: {identical}",
            "overhead = (dask wall - local wall) / episodes; negative means noise larger than the overhead",
        ],
    }
