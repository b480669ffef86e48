"""Shape metrics of a reconstruction against a ground-truth cloud, as reconstruction benchmarks score them.

Both clouds are (N, 3) and (G, 3) points in one frame (metres). With d(p, Q) the distance from p to
its nearest neighbour in Q:

- **precision** at τ (Tanks and Temples): the percentage of reconstruction points with
  d(p, GT) < τ — how much of what was reconstructed is right;
- **recall** at τ: the percentage of ground-truth points with d(g, REC) < τ — how much of the object
  was reconstructed;
- **F-score** at τ: 2 P R / (P + R) (0 when both are 0);
- **accuracy**: the mean of d(p, GT) over the reconstruction (DTU "accuracy", metres);
- **completion**: the mean of d(g, REC) over the ground truth (DTU "completeness", metres);
- **Chamfer**: the mean of accuracy and completion, (acc + comp) / 2 — the DTU / Middlebury
  convention (not their sum, and not of squared distances: both other variants are in use).

Unlike the voxel completeness (``mapping.metrics``) nothing is binned: a rigid offset below τ costs
nothing at τ and a smeared reconstruction loses precision. Every score is invariant to a rigid motion
applied to both clouds and P(rec, gt) = R(gt, rec), so F is symmetric in the two clouds.

Empty inputs never raise: an empty reconstruction scores P = R = F = 0 with accuracy NaN (a mean over
no points) and completion and Chamfer +inf (no ground-truth point has a neighbour); an empty ground
truth scores 0 with accuracy +inf and completion NaN. ``ShapeScore.to_record`` writes non-finite
distances as None (JSON has no NaN).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from mapping.errors import InvalidInputError

#: Distance thresholds τ (metres) scored by default: 1, 2, 3 and 5 cm.
DEFAULT_TAUS_M: tuple[float, ...] = (0.01, 0.02, 0.03, 0.05)


#: A cell for ``ShapeScorer(far_cell_m=...)``: distances beyond max τ to a thinned reconstruction.
FAR_CELL_M = 0.01


def _first_per_cell(points: np.ndarray, cell_m: float) -> np.ndarray:
    """Sorted indices (M,) of the first point (N, 3) in each ``cell_m`` cell."""
    keys = np.floor(points / cell_m).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if float(span[0]) * float(span[1]) * float(span[2]) >= 2.0**62:  # kilometres of cloud: row-wise
        _, first = np.unique(keys, axis=0, return_index=True)
    else:  # one int64 code per cell (far faster than unique over rows)
        _, first = np.unique((keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2], return_index=True)
    return np.sort(first)


def _cloud(points: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.size == 0:
        return np.zeros((0, 3))
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidInputError(f"{name} must be an (N, 3) array, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InvalidInputError(f"{name} has non-finite values")
    return p


def _taus(taus_m: Sequence[float]) -> tuple[float, ...]:
    out = tuple(float(t) for t in taus_m)
    if not out or not all(math.isfinite(t) and t > 0 for t in out):
        raise InvalidInputError(f"taus_m must be positive and finite, got {list(taus_m)}")
    return out


def _fscore(p: float, r: float) -> float:
    return 0.0 if p + r <= 0.0 else 2.0 * p * r / (p + r)


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class ShapeScore:
    """Scores of one reconstruction; per-τ tuples follow ``taus_m``; percentages and metres."""

    taus_m: tuple[float, ...]
    precision: tuple[float, ...]
    recall: tuple[float, ...]
    fscore: tuple[float, ...]
    accuracy_m: float
    completion_m: float
    chamfer_m: float
    n_points: int
    n_gt: int

    def at(self, tau_m: float) -> tuple[float, float, float]:
        """(precision, recall, F) at ``tau_m``, which must be one of ``taus_m``."""
        for i, t in enumerate(self.taus_m):
            if abs(t - tau_m) < 1e-12:
                return self.precision[i], self.recall[i], self.fscore[i]
        raise KeyError(f"tau {tau_m} m not scored (taus_m = {list(self.taus_m)})")

    def to_record(self) -> dict[str, Any]:
        """JSON-ready dict; non-finite distances as None. ``taus_m`` is left out (the run records it)."""
        return {
            "precision": [float(v) for v in self.precision],
            "recall": [float(v) for v in self.recall],
            "fscore": [float(v) for v in self.fscore],
            "accuracy_m": _finite_or_none(self.accuracy_m),
            "completion_m": _finite_or_none(self.completion_m),
            "chamfer_m": _finite_or_none(self.chamfer_m),
            "n_points": int(self.n_points),
        }


def _score(d_rec: np.ndarray, d_gt: np.ndarray, taus: tuple[float, ...], n_points: int) -> ShapeScore:
    """Scores from the nearest-neighbour distances rec→gt (N,) and gt→rec (G,) of a reconstruction of
    ``n_points``."""
    n, g = len(d_rec), len(d_gt)
    precision = tuple(100.0 * float(np.count_nonzero(d_rec < t)) / n if n else 0.0 for t in taus)
    recall = tuple(100.0 * float(np.count_nonzero(d_gt < t)) / g if g else 0.0 for t in taus)
    # A mean over no points is NaN; a point without a neighbour is at +inf (see the module docstring).
    acc = float(d_rec.mean()) if n else math.nan
    comp = float(d_gt.mean()) if g else math.nan
    chamfer = math.inf if math.isinf(acc) or math.isinf(comp) else 0.5 * (acc + comp)
    return ShapeScore(
        taus_m=taus,
        precision=precision,
        recall=recall,
        fscore=tuple(_fscore(p, r) for p, r in zip(precision, recall, strict=True)),
        accuracy_m=acc,
        completion_m=comp,
        chamfer_m=chamfer,
        n_points=n_points,
        n_gt=g,
    )


class ShapeScorer:
    """Scores reconstructions against one ground truth (G, 3); its k-d trees are built once.

    ``recall_points`` (R, 3), default the ground truth itself, are the points recall and completion
    average over. Precision needs a dense ground truth (a reconstruction point on the surface must
    find a ground-truth point well within τ), recall does not: each point's test is exact, and a
    uniform subsample of the surface only estimates the observed area fraction (standard error
    below 0.5/sqrt(R)) at a fraction of the cost.

    Cost: a nearest-neighbour query from a point d off a dense surface visits every ground-truth point
    within d, so the reconstruction → ground truth distances are found exactly up to the largest τ,
    and beyond it against ``recall_points`` (with the default, exactly; with a subsample, too long
    by at most the subsample's covering radius, a few millimetres on distances above max τ). This
    took the estimated frame's smeared clouds from ~1 s to ~0.3 s of CPU per score. The other way,
    with ``far_cell_m`` (e.g. ``FAR_CELL_M``, 1 cm) ground truth → reconstruction distances beyond max τ
    (the unobserved part of the object) are taken to the reconstruction thinned to one point per cell:
    too long by at most the cell's diagonal on distances above max τ, so completion and Chamfer come
    out a little high; recall stays exact. With the defaults every score is exact.
    ``max_points``: precision and accuracy average over at most this many reconstruction points,
    every ceil(N / max_points)-th (None: all); the same Monte-Carlo argument as for recall (standard
    error below 0.5/sqrt(max_points)), while recall and completion always use the whole
    reconstruction. ``workers`` is handed to ``cKDTree.query`` (1: one thread, polite to a shared
    machine)."""

    def __init__(
        self,
        gt_points: np.ndarray,
        taus_m: Sequence[float] = DEFAULT_TAUS_M,
        recall_points: np.ndarray | None = None,
        max_points: int | None = None,
        far_cell_m: float | None = None,
        workers: int = 1,
    ) -> None:
        self.gt = _cloud(gt_points, "gt_points")
        self.recall_gt = self.gt if recall_points is None else _cloud(recall_points, "recall_points")
        self.taus_m = _taus(taus_m)
        self.workers = int(workers)
        if max_points is not None and max_points < 1:
            raise InvalidInputError(f"max_points must be >= 1 or None, got {max_points}")
        self.max_points = max_points
        self.far_cell_m = far_cell_m
        self._tree = cKDTree(self.gt) if len(self.gt) else None
        subsampled = recall_points is not None and len(self.recall_gt) > 0
        self._far_tree = cKDTree(self.recall_gt) if subsampled else self._tree

    def _rec_to_gt(self, rec: np.ndarray) -> np.ndarray:
        """Distances (N,) from each reconstruction point to the ground truth (see the class docstring)."""
        assert self._tree is not None and self._far_tree is not None
        bound = max(self.taus_m)
        d = np.asarray(self._tree.query(rec, k=1, distance_upper_bound=bound, workers=self.workers)[0])
        far = ~np.isfinite(d)
        if np.any(far):
            d[far] = self._far_tree.query(rec[far], k=1, workers=self.workers)[0]
            d[far] = np.maximum(d[far], bound)  # the dense pass found nothing closer than the bound
        return d

    def _gt_to_rec(self, rec: np.ndarray) -> np.ndarray:
        """Distances (R,) from each recall point to the reconstruction: exact up to max τ, beyond it to
        the reconstruction thinned to one point per ``far_cell_m`` cell if set (long by at most that
        cell's diagonal; far queries into a dense cloud are what costs), else exact."""
        bound = max(self.taus_m)
        tree = cKDTree(rec)
        d = np.asarray(tree.query(self.recall_gt, k=1, distance_upper_bound=bound, workers=self.workers)[0])
        far = ~np.isfinite(d)
        if not np.any(far):
            return d
        if self.far_cell_m is not None:
            tree = cKDTree(rec[_first_per_cell(rec, self.far_cell_m)])
        d[far] = np.maximum(tree.query(self.recall_gt[far], k=1, workers=self.workers)[0], bound)
        return d

    def score(self, points: np.ndarray) -> ShapeScore:
        """Scores of reconstruction points (N, 3) in the ground truth's frame."""
        rec = _cloud(points, "points")
        n, g = len(rec), len(self.recall_gt)
        d_rec = np.full(n, math.inf)  # no ground truth: no neighbour
        if n and self._tree is not None:
            stride = 1 if self.max_points is None else -(-n // self.max_points)
            d_rec = self._rec_to_gt(rec[::stride])
        d_gt = np.full(g, math.inf)  # empty reconstruction: no neighbour
        if n and g:
            d_gt = self._gt_to_rec(rec)
        return _score(d_rec, d_gt, self.taus_m, n)


def shape_scores(
    points: np.ndarray, gt_points: np.ndarray, taus_m: Sequence[float] = DEFAULT_TAUS_M
) -> ShapeScore:
    """Precision / recall / F at each τ, accuracy, completion and Chamfer of reconstruction ``points``
    (N, 3) against ``gt_points`` (G, 3), both in one frame; see the module docstring."""
    return ShapeScorer(gt_points, taus_m).score(points)


def curve_area(values: Sequence[float | None]) -> float:
    """Area under a per-iteration curve k = 1..K divided by K: the mean of ``values[1:]`` (k = 0, the
    initial view, is left out as for the mean completeness); NaN when there is nothing to average."""
    v = [float(x) for x in list(values)[1:] if x is not None and math.isfinite(float(x))]
    return float(np.mean(v)) if v else math.nan
