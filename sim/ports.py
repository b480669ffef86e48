"""The two small ports the episode loop talks to, and the messages they carry (re-exported).

The in-process experiment runner and the distributed demo run the same episode loop against two
implementations of these ports: direct calls (``sim.local``) or Zenoh clients (``bridge.clients``).
Same seed and config give the same viewpoints and completeness through either.

An episode is identified by ``episode_id``; the Zenoh implementations use it as the target / robot id
in key expressions, so every episode gets fresh estimator and planner state on the services.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from mapping.frame import DepthFrame
from planner.request import PlanRequest

if TYPE_CHECKING:
    from estimator.belief import Belief
    from planner import PlanResult
    from planner.map_frame import FusionOutcome

__all__ = ["DepthFrame", "EstimatorPort", "PlanRequest", "PlannerPort"]


class EstimatorPort(Protocol):
    """Where measurements go and beliefs come from."""

    def start_episode(self, episode_id: str) -> None:
        """Forget all state; the next ``update`` is the first measurement of a new target."""

    def update(
        self, t_s: float, xy: np.ndarray, sigma_m: float | None = None, cov: np.ndarray | None = None
    ) -> Belief:
        """Apply one position measurement (2,) at ``t_s``; return the current belief at ``t_s``.

        ``sigma_m`` overrides the estimator's default noise; ``cov`` (2, 2) (m^2, symmetric positive
        definite) overrides both with a full measurement covariance."""

    def belief_at(self, t_s: float) -> Belief:
        """Belief at ``t_s`` >= the latest measurement time (predicted when later)."""


class PlannerPort(Protocol):
    """Where depth frames go and viewpoints come from."""

    def start_episode(self, episode_id: str) -> None:
        """Forget the map and any warm-start state."""

    def integrate(self, frame: DepthFrame) -> FusionOutcome | None:
        """Fuse a depth frame into the object-centric map, in the object frame estimated at ``frame.t_s``
        (with registration on: at the registered map pose). Returns the outcome, or None when the port
        could not learn it (a remote planner that did not answer in time)."""

    def plan(self, request: PlanRequest) -> PlanResult:
        """Choose the next viewpoint."""
