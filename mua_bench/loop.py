"""Benchmark of the in-process closed loop: per-stage timings of real episodes (``mua-nbv bench loop``).

Stages per iteration: ``plan`` (whole planner call, and its own sub-stages as ``plan.<stage>``),
``estimate`` (measurement + belief query), ``render`` (pybullet depth), ``fuse`` (map integration),
``metric`` (completeness bookkeeping), ``shape`` (the shape metrics in three frames; neither is part
of a deployed loop), and ``iteration`` (their sum).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from sim.episode import make_scene, run_episode
from sim.local import local_ports
from sim.settings import system_config_from_mapping


def _row(stage: str, values: list[float]) -> dict[str, Any]:
    a = np.asarray(values, dtype=float)
    return {
        "stage": stage,
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "n": len(a),
        "mean_ms": float(a.mean()),
    }


def run(quick: bool = False) -> dict[str, Any]:
    """Run ``3`` episodes of 10 iterations with the default method (mc, N = 40); quick: 1 × 2, N = 10."""
    episodes, iterations = (1, 2) if quick else (3, 10)
    data: dict[str, Any] = {"episode": {"iterations": iterations}}
    if quick:
        data["planner"] = {"n_samples": 10}
    cfg = system_config_from_mapping(data)
    scene = make_scene(cfg)
    stages: dict[str, list[float]] = {}
    t0 = time.perf_counter()
    try:
        for seed in range(episodes):
            est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner)
            result = run_episode(cfg, est, plan, seed=seed, scene=scene)
            for it in result.iterations[1:]:
                timing = dict(it["timing_ms"])
                timing["iteration"] = sum(timing.values())
                for name, ms in it.get("planner_timing_ms", {}).items():
                    timing[f"plan.{name}"] = ms
                for name, ms in timing.items():
                    stages.setdefault(name, []).append(float(ms))
    finally:
        scene.close()
    wall = time.perf_counter() - t0
    order = ["iteration", "plan", "estimate", "render", "fuse", "metric", "shape"]
    names = order + sorted(n for n in stages if n not in order)
    return {
        "name": "loop",
        "rows": [_row(n, stages[n]) for n in names if n in stages],
        "notes": [
            f"{episodes} episode(s) x {iterations} iterations, policy {cfg.planner.policy.value}, "
            f"N = {cfg.planner.n_samples}, target {cfg.sim.target}, trajectory {cfg.trajectory.kind}; "
            f"wall {wall:.1f} s",
            "the first plan of each episode is cold (no warm start) and is included",
        ],
    }
