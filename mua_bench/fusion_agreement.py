"""Labels of the pooled fusion path against the exact per-pixel rule on rendered closed-loop episodes.

Runs in-process episodes (pybullet, default config, camera at 640x480 and 1280x720 with the default
field of view), records every depth frame the planner fuses, replays them into two fresh maps -- the
pooled rule (default above 320x240) and the exact rule -- and prints the share of observed voxels whose
label differs. Usage: ``.venv/bin/python -m mua_bench.fusion_agreement [--seeds 3] [--iterations 10]``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from typing import Any

import numpy as np

from mapping import Label, VoxelMap
from mapping.fusion import pool_size
from sim.episode import run_episode
from sim.local import local_ports
from sim.settings import system_config_from_mapping


def _camera(width: int, height: int) -> dict[str, Any]:
    s = width / 320
    return {
        "width": width,
        "height": height,
        "fx": 277.19 * s,
        "fy": 277.19 * s,
        "cx": width / 2,
        "cy": height / 2 - 1,
    }


def _replay(frames: list[tuple[np.ndarray, np.ndarray, np.ndarray]], pool: int | None) -> np.ndarray:
    m = VoxelMap()
    for depth, K, T in frames:
        m.integrate(depth, K, T, pool=pool)
    return m.labels.copy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--iterations", type=int, default=10)
    args = ap.parse_args()
    frames_by_map: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    integrate = VoxelMap.integrate

    def recording(self: VoxelMap, depth: np.ndarray, K: np.ndarray, T: np.ndarray, **kw: Any) -> Any:
        frames_by_map.setdefault(id(self), []).append((np.array(depth), np.array(K), np.array(T)))
        return integrate(self, depth, K, T, **kw)

    VoxelMap.integrate = recording  # type: ignore[method-assign,assignment]
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as cache:
        for width, height in ((640, 480), (1280, 720)):
            cam = _camera(width, height)
            cfg = system_config_from_mapping(
                {"sim": {"cache_dir": cache}, "episode": {"iterations": args.iterations}, "camera": cam}
            )
            for seed in range(args.seeds):
                frames_by_map.clear()
                est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner)
                run_episode(cfg, est, plan, seed=seed)
                frames = max(frames_by_map.values(), key=len)  # the planner's map (not ground truth)
                exact, pooled = _replay(frames, 1), _replay(frames, None)
                observed = (exact != Label.UNKNOWN) | (pooled != Label.UNKNOWN)
                differ = int(((exact != pooled) & observed).sum())
                rows.append(
                    {
                        "resolution": f"{width}x{height}",
                        "pool": pool_size(frames[0][1], cfg.map.resolution, cfg.map.max_range_m),
                        "seed": seed,
                        "frames": len(frames),
                        "observed": int(observed.sum()),
                        "differ": differ,
                        "differ_pct": 100.0 * differ / max(int(observed.sum()), 1),
                        "occupied_exact": int((exact == Label.OCCUPIED).sum()),
                        "occupied_pooled": int((pooled == Label.OCCUPIED).sum()),
                    }
                )
                print(json.dumps(rows[-1]))
    VoxelMap.integrate = integrate  # type: ignore[method-assign]
    worst = max(float(r["differ_pct"]) for r in rows)
    print(f"worst: {worst:.3f} % of observed voxels differ (target <= 0.5 %)")


if __name__ == "__main__":
    main()
