"""Per-iteration shape metrics of an episode's reconstruction in the true, estimated and aligned frames.

The reconstruction scored is the depth returns kept one per 5 mm cell (``sim.metrics.FirstReturns``,
``sim.shape_voxel_m``): the 3 cm voxel centres the completeness bins would put up to 2.6 cm of
binning error into a score at τ = 1-2 cm. The three clouds are the same returns placed

- in the **true** object frame (the simulator's pose of each frame),
- in the **estimated** object frame (as ``sim.estimated_frame.EstimatedReconstruction`` places them),
- **aligned**: the estimated-frame cloud moved by the planar transform the completeness alignment
  found (``sim.alignment``), so shape and placement are scored apart.

Each is scored against points sampled on the mesh surface every 4 mm (``sim.ground_truth.sample_surface``) by
``mapping.shape_metrics``. A record holds only the scores (a few numbers per frame), never the clouds,
so episode records stay small enough to ship between processes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mapping.shape_metrics import FAR_CELL_M, ShapeScorer
from sim.estimated_frame import EstimatedReconstruction
from sim.metrics import FirstReturns

#: The headline threshold (F-score at 2 cm); it must be one of ``sim.shape_taus_m``.
HEADLINE_TAU_M = 0.02
FRAMES = ("true", "estimated", "aligned")
#: Recall and completion average over every 8th surface sample (i.i.d. uniform, so again a uniform
#: sample of the surface: ~11 000 points on the bunny, standard error of a recall below 0.5 %; each
#: point's test stays exact at every τ); precision and accuracy look up all of them.
RECALL_STRIDE = 8
#: Precision and accuracy average over at most this many points of a reconstruction (every k-th by
#: cell key, spread over the whole cloud; standard error below 0.8 %), recall uses all of it. A
#: smeared estimated-frame cloud of 30 000-70 000 points, each a few cm off the surface, made the
#: metrics most of an episode's CPU time.
MAX_PRECISION_POINTS = 4000
# Distances beyond max τ from the ground truth are taken to the reconstruction thinned to 1 cm cells
# (FAR_CELL_M): completion a little long on the unobserved part, recall exact.


class EpisodeShape:
    """Keeps the true-frame fine cloud and scores the three frames once per iteration."""

    def __init__(self, gt_surface: np.ndarray, taus_m: tuple[float, ...], voxel_m: float) -> None:
        self.scorer = ShapeScorer(
            gt_surface,
            taus_m,
            recall_points=gt_surface[::RECALL_STRIDE],
            max_points=MAX_PRECISION_POINTS,
            far_cell_m=FAR_CELL_M,
        )
        self.true = FirstReturns(voxel_m)

    def add_true(self, points_obj: np.ndarray) -> None:
        """Add a frame's returns (N, 3) in the true object frame."""
        self.true.add(points_obj)

    def score(self, estimated: EstimatedReconstruction) -> dict[str, dict[str, Any]]:
        """``{frame: ShapeScore.to_record()}`` for the true, estimated and aligned frames (after
        ``estimated.aligned`` of this iteration, whose transform the aligned frame reuses)."""
        est = estimated.shape_points()
        return {
            "true": self.scorer.score(self.true.points()).to_record(),
            "estimated": self.scorer.score(est).to_record(),
            "aligned": self.scorer.score(estimated.shape_points(aligned=True)).to_record(),
        }


def headline_index(taus_m: tuple[float, ...]) -> int:
    """Index of ``HEADLINE_TAU_M`` in ``taus_m``."""
    for i, t in enumerate(taus_m):
        if abs(t - HEADLINE_TAU_M) < 1e-9:
            return i
    raise ValueError(f"sim.shape_taus_m must contain {HEADLINE_TAU_M} (the headline F-score), got {taus_m}")


def run_summary(iterations: list[dict[str, Any]], taus_m: tuple[float, ...]) -> dict[str, Any]:
    """Run-level shape fields from the per-iteration ``shape`` records: F at the headline τ per frame
    as a curve, its final value and its mean over iterations 1..K (area under the curve / K, as the
    mean completeness), the final F at every τ and the final Chamfer (m, None when undefined)."""
    from mapping.shape_metrics import curve_area

    h = headline_index(taus_m)
    out: dict[str, Any] = {"shape_taus_m": [float(t) for t in taus_m]}
    for frame in FRAMES:
        suffix = "" if frame == "true" else f"_{frame}"
        curve = [float(it["shape"][frame]["fscore"][h]) for it in iterations]
        last = iterations[-1]["shape"][frame]
        out[f"fscore{suffix}"] = curve
        out[f"final_fscore{suffix}"] = curve[-1]
        out[f"mean_fscore{suffix}"] = curve_area(curve)
        out[f"final_fscore_by_tau{suffix}"] = list(last["fscore"])
        out[f"final_chamfer_m{suffix}"] = last["chamfer_m"]
    return out
