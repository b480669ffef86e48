"""The shape metrics' ceiling per target: the paper's 24-view ground-truth cloud scored against the
points sampled on the mesh (what a robot on the 1.7 m ring can ever see).

``.venv/bin/python -m mua_bench.shape_ceiling [bunny duck teddy]``
"""

from __future__ import annotations

import sys

import numpy as np

from mapping.camera import Camera
from mapping.shape_metrics import DEFAULT_TAUS_M, ShapeScorer
from sim.ground_truth import load_ground_truth, sample_surface
from sim.meshes import load_target
from sim.shape_episode import RECALL_STRIDE


def main(targets: list[str]) -> int:
    print("| target | precision @1/2/3/5 cm | recall @1/2/3/5 cm | F@2cm | accuracy | completion |")
    print("|---|---|---|---|---|---|")
    for name in targets:
        target = load_target(name, 0.9)
        views, _ = load_ground_truth(target, Camera())
        surface = sample_surface(target)
        s = ShapeScorer(surface, DEFAULT_TAUS_M, recall_points=surface[::RECALL_STRIDE]).score(
            np.asarray(views, dtype=float)
        )
        p = " / ".join(f"{v:.1f}" for v in s.precision)
        r = " / ".join(f"{v:.1f}" for v in s.recall)
        print(
            f"| {name} | {p} | {r} | {s.at(0.02)[2]:.1f} | {1e3 * s.accuracy_m:.1f} mm"
            f" | {1e3 * s.completion_m:.1f} mm |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["bunny", "duck", "teddy"]))
