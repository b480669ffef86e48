"""What an episode returns: its per-iteration records and revealed voxels, and the JSON record of a
run (``sim.episode`` re-exports ``EpisodeResult``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim.frame_stats import run_stats
from sim.registration_truth import outcome_counts
from sim.shape_episode import run_summary


@dataclass
class EpisodeResult:
    """Per-iteration records (k = 0 is the initial view) and the revealed voxels (true object frame)."""

    seed: int
    episode_id: str
    iterations: list[dict[str, Any]]
    revealed_centers: np.ndarray
    revealed_iteration: np.ndarray
    labels: dict[str, Any] = field(default_factory=dict)
    shape_taus_m: tuple[float, ...] = (0.01, 0.02, 0.03, 0.05)

    @property
    def completeness(self) -> list[float]:
        """Comp(k) in percent, true object frame, k = 0..K."""
        return [it["completeness"] for it in self.iterations]

    @property
    def completeness_estimated(self) -> list[float]:
        """Comp(k) with the points placed in the estimated object frame, k = 0..K."""
        return [it["completeness_estimated"] for it in self.iterations]

    @property
    def completeness_aligned(self) -> list[float]:
        """Comp(k) of the estimated-frame reconstruction after a rigid alignment to the ground truth."""
        return [it["completeness_aligned"] for it in self.iterations]

    @property
    def final_completeness(self) -> float:
        return self.completeness[-1]

    @property
    def mean_completeness(self) -> float:
        """Mean of Comp(k) over the planning iterations k = 1..K (area under the curve / K)."""
        return float(np.mean(self.completeness[1:]))

    def to_record(self) -> dict[str, Any]:
        """JSON-ready record: labels, seed, curves, summary and the per-iteration details."""
        comp, est, ali = self.completeness, self.completeness_estimated, self.completeness_aligned
        reg_ms = [(it.get("registration") or {}).get("time_ms") for it in self.iterations[1:]]
        return {
            **self.labels,
            "seed": self.seed,
            "episode_id": self.episode_id,
            "completeness": comp,
            "completeness_estimated": est,
            "final_completeness": comp[-1],
            "final_completeness_estimated": est[-1],
            "mean_completeness": float(np.mean(comp[1:])),
            "mean_completeness_estimated": float(np.mean(est[1:])),
            "completeness_aligned": ali,
            "final_completeness_aligned": ali[-1],
            "mean_completeness_aligned": float(np.mean(ali[1:])),
            "position_error_m": [it["pose_error"]["position_m"] for it in self.iterations],
            "heading_error_deg": [it["pose_error"]["heading_deg"] for it in self.iterations],
            "registration_ms": reg_ms,
            "registration_outcomes": outcome_counts(self.iterations),
            "plan_ms": [it["timing_ms"].get("plan") for it in self.iterations[1:]],
            **run_stats(self.iterations),
            **run_summary(self.iterations, self.shape_taus_m),
            "iterations": self.iterations,
        }
