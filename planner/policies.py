"""Selection rules of the compared methods (design.md §5). Candidates, reachability and the map are
shared; only the choice differs. Every rule returns an index into the candidate list.

Ties are broken deterministically by the least robot travel (``reachability.travel_cost``), then by
the lower index.
"""

from __future__ import annotations

import numpy as np

from planner.config import Policy

#: Which policies score candidates with the PB-NBV score (and so need the clustered map).
SCORED = frozenset({Policy.MC, Policy.MEAN, Policy.NONPREDICTIVE})

#: Distances to the predicted centre closer than this (m) count as equal for ``tracking``.
TRACKING_TIE_M = 1e-9


def _least_travel(candidates: np.ndarray, travel: np.ndarray) -> int:
    return int(candidates[np.argmin(travel[candidates])])  # first minimum -> lower index


def select_best(scores: np.ndarray, allowed: np.ndarray, travel: np.ndarray) -> int:
    """argmax of ``scores`` (n,) over the boolean mask ``allowed`` (n,); equal scores -> least travel."""
    idx = np.flatnonzero(allowed)
    best = np.max(scores[idx])
    return _least_travel(idx[scores[idx] == best], travel)


def select_tracking(xy: np.ndarray, center_xy: np.ndarray, allowed: np.ndarray, travel: np.ndarray) -> int:
    """The allowed candidate (xy (n, 2)) closest to the predicted object centre; ties -> least travel."""
    idx = np.flatnonzero(allowed)
    dist = np.hypot(xy[idx, 0] - center_xy[0], xy[idx, 1] - center_xy[1])
    return _least_travel(idx[dist <= dist.min() + TRACKING_TIE_M], travel)


def select_random(allowed: np.ndarray, rng: np.random.Generator) -> int:
    """Uniform choice over the allowed candidates."""
    idx = np.flatnonzero(allowed)
    return int(idx[rng.integers(idx.size)])
