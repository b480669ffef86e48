"""Estimator latency: one ``update`` (which includes the 4x4 marginal covariance) per backend, and one
``predict``; p50 / p99 over >= 1,000 steady-state updates (``quick``: 50). With pose tracking: one
``update_pose`` (9x9 covariance) and one late pose inserted half a step back (re-applies the window).

Run with ``mua-nbv bench estimator``. Targets: isam2 p50 <= 0.5 ms, batch p50 <= 1 ms.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from estimator.smoother import BACKENDS, SmootherConfig, make_smoother

TARGET_P50_MS = {"isam2": 0.5, "batch": 1.0}


def _row(stage: str, samples_ns: list[int], **extra: Any) -> dict[str, Any]:
    ms = np.asarray(samples_ns, dtype=float) / 1e6
    return {
        "stage": stage, "p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
        "n": len(samples_ns), **extra,
    }


def _measure(backend: str, n: int, rng: np.random.Generator) -> tuple[list[int], list[int]]:
    """Update and predict latencies (ns) after the window has filled (a steady-state graph)."""
    cfg = SmootherConfig(backend=backend)
    sm = make_smoother(cfg)
    t = 0.0
    warmup = 2 * cfg.window
    updates, predicts = [], []
    for k in range(warmup + n):
        t += float(rng.uniform(0.5, 1.5))  # irregular Δt, ~1 s planning steps
        z = np.array([0.5 * t, 0.1 * t]) + rng.normal(0.0, cfg.meas_sigma, 2)
        t0 = time.perf_counter_ns()
        sm.update(t, z)
        t1 = time.perf_counter_ns()
        sm.predict(t + 1.0)
        t2 = time.perf_counter_ns()
        if k >= warmup:
            updates.append(t1 - t0)
            predicts.append(t2 - t1)
    return updates, predicts


def _measure_pose(
    backend: str, n: int, rng: np.random.Generator, lateral_sigma_mps: float | None = None
) -> tuple[list[int], list[int]]:
    """``update_pose`` latencies (ns): in order (a fix then a pose per step), and late (the pose of each
    step arrives after the next step's fix, half a step back: out-of-order insertion)."""
    cfg = SmootherConfig(backend=backend)
    if lateral_sigma_mps is not None:
        cfg = replace(cfg, lateral_sigma_mps=lateral_sigma_mps)
    sm = make_smoother(cfg)
    cov3 = np.diag([1e-4, 1e-4, 1e-3])
    warmup = 2 * cfg.window
    in_order: list[int] = []
    late: list[int] = []
    for k in range(warmup + n):
        t = float(k)
        z = np.array([0.5 * t, 0.1 * t]) + rng.normal(0.0, cfg.meas_sigma, 2)
        sm.update(t, z)
        pose = np.array([0.5 * t, 0.1 * t, 0.2]) + rng.normal(0.0, 0.01, 3)
        if k % 2 == 0:
            sm.update(t + 0.5, z + 0.25)  # the next fix arrives first; the pose below is half a step late
        t0 = time.perf_counter_ns()
        sm.update_pose(t, pose, cov3)
        t1 = time.perf_counter_ns()
        if k >= warmup:
            (in_order if k % 2 else late).append(t1 - t0)
    return in_order, late


def run(quick: bool = False) -> dict[str, Any]:
    """Per backend: latency of one update incl. the 4x4 covariance, and of one one-step prediction."""
    n = 50 if quick else 1000
    rng = np.random.default_rng(0)
    rows: list[dict[str, Any]] = []
    for backend in BACKENDS:
        updates, predicts = _measure(backend, n, rng)
        target = TARGET_P50_MS.get(backend)
        update_row = _row(f"{backend}: update + 4x4 cov", updates, backend=backend)
        if target is not None:
            update_row["target_p50_ms"] = target
            update_row["meets_target"] = bool(update_row["p50_ms"] <= target)
        rows.append(update_row)
        rows.append(_row(f"{backend}: predict", predicts, backend=backend))
    for backend in BACKENDS:
        in_order, late = _measure_pose(backend, n, rng)
        rows.append(_row(f"{backend}: update_pose + 9x9 cov", in_order, backend=backend))
        rows.append(_row(f"{backend}: late update_pose (re-applies the window)", late, backend=backend))
    for backend in BACKENDS:
        in_order, late = _measure_pose(backend, n, rng, lateral_sigma_mps=0.0)
        rows.append(_row(f"{backend}: update_pose + 9x9 cov, no lateral factor", in_order, backend=backend))
        rows.append(_row(f"{backend}: late update_pose, no lateral factor", late, backend=backend))
    notes = [
        "window 10, q_c 0.010, sigma 0.10 m, irregular dt in [0.5, 1.5] s; timed after 20 warm-up updates",
        "update includes validation, the GTSAM update, the 4x4 joint marginal and building the Belief",
        "update_pose rows: pose tracking on, a fix and a pose per 1 s step; late = the pose arrives after"
        " the next fix, 0.5 s back, so the window (10 states, ~20 measurements) is re-applied",
        "update_pose rows use the default config (lateral-velocity factor on, one more linear factor per"
        " state); 'no lateral factor': the same with lateral_sigma_mps = 0",
        "the machine is shared: other processes add noise, mostly to p99",
    ]
    if quick:
        notes.append("quick run: few iterations, not a measurement")
    return {"name": "estimator", "rows": rows, "notes": notes}
