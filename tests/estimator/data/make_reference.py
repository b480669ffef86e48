"""Record what the 4-state smoother returns on fixed position-fix sequences (run once, before pose
tracking existed: ``python tests/estimator/data/make_reference.py``). ``test_est_bit_identical.py``
replays the same sequences and requires every float to be bit-identical, so pose tracking and
out-of-order insertion provably change nothing while no pose measurement arrives.

Floats are stored with ``float.hex`` (exact).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from estimator import SmootherConfig, make_smoother

OUT = Path(__file__).with_name("reference_4state.json")


def sequences() -> list[dict[str, Any]]:
    """Deterministic sequences: irregular dt, equal times, sigma / full-cov overrides, a stop (heading
    fallback), several configs; each step is ``[t, x, y, sigma or None, cov 2x2 or None]``."""
    rng = np.random.default_rng(20261215)
    out = []
    cfgs: list[dict[str, Any]] = [
        {"backend": b} for b in ("kalman", "isam2", "batch")
    ] + [
        {"backend": "isam2", "window": 3, "q_c": 0.005, "min_speed_mps": 0.1},
        {"backend": "batch", "window": 4, "q_c": 0.015, "meas_sigma": 0.2},
        {"backend": "isam2", "robust": "huber"},
        {"backend": "batch", "robust": "cauchy", "window": 5},
        {"backend": "kalman", "window": 2, "init_pos_var": 2.0, "init_vel_var": 0.5},
    ]
    for cfg in cfgs:
        steps: list[list[Any]] = []
        t, pos, vel = float(rng.uniform(-5, 5)), rng.normal(size=2), rng.normal(0, 0.5, 2)
        for k in range(40):
            dt = 0.0 if rng.random() < 0.1 else float(rng.uniform(0.05, 2.0))
            if 25 <= k < 32:
                vel = vel * 0.0  # a stop: the heading falls back to the previous one
            t, pos = t + dt, pos + dt * vel
            z = pos + rng.normal(0, 0.1, 2)
            sigma = float(rng.uniform(0.05, 0.3)) if rng.random() < 0.2 else None
            cov = None
            if rng.random() < 0.2:
                a = rng.normal(size=(2, 2))
                cov = (0.01 * (a @ a.T + 0.5 * np.eye(2))).tolist()
            steps.append([t, float(z[0]), float(z[1]), sigma, cov])
        out.append({"config": cfg, "steps": steps})
    return out


def hexes(a: Any) -> Any:
    return [hexes(x) for x in a] if isinstance(a, list | np.ndarray) else float(a).hex()


def record(seq: dict[str, Any]) -> list[dict[str, Any]]:
    """Per step: the current belief, the one-step prediction and 8 Monte Carlo samples of it."""
    sm = make_smoother(SmootherConfig(**seq["config"]))
    rows = []
    for i, (t, x, y, sigma, cov) in enumerate(seq["steps"]):
        b = sm.update(t, np.array([x, y]), sigma, cov=None if cov is None else np.array(cov))
        p = sm.predict(t + 1.0)
        samples = p.sample(np.random.default_rng(i), 8)
        rows.append({
            "t": hexes(b.t), "mean": hexes(b.mean), "cov": hexes(b.cov),
            "prev_heading": hexes(b.prev_heading_rad), "heading": hexes(b.heading_rad),
            "pred_mean": hexes(p.mean), "pred_cov": hexes(p.cov), "pred_heading": hexes(p.heading_rad),
            "samples": hexes(samples), "sample_headings": hexes(p.sample_headings(samples)),
        })
    return rows


def main() -> None:
    data = [{"config": s["config"], "steps": s["steps"], "expected": record(s)} for s in sequences()]
    OUT.write_text(json.dumps(data, separators=(",", ":")) + "\n")


if __name__ == "__main__":
    main()
