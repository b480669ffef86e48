"""The joint PB-NBV score of several robots' views on one target, and the rules that keep robots apart
(``docs/multi-robot.md``).

Per object-pose sample n, a robot's view c scores as in ``planner.score`` -- depth-rank weighted
projected frontier area minus weighted occupied area -- except that a frontier ellipsoid a robot
earlier in the planning order SEES in that sample (in its image, with a depth-rank weight of at least
``seen_min_weight``: PB-NBV's depth ranks are its only model of occlusion, and without them every view
of a small object "sees" its far side too) gives no gain: it is credited once, to the first robot
that sees it. Ranks stay those of the view's own
ellipsoid set (a seen ellipsoid is still there and still occludes), and the occupied penalty is not
extended to teammates' frontier: the penalty stands for surface already in the map, and what a
teammate sees this step is not in it yet (it only stops paying). The joint score of an ordered tuple
of views is the sum of these marginal scores, averaged over the SAME samples for every robot.

Separation: a candidate of robot r is clear when (a) it is at least ``separation_m`` from every
earlier robot's straight path (current pose -> chosen pose) and (b) r's own path keeps every robot
not yet planned at least ``min(separation_m, their current distance)`` away (robots that start
closer than the separation may stay where they are).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mapping.camera import Camera
from planner.ellipsoids import Ellipsoids
from planner.projection import project
from planner.score import depth_rank_weights, relative_poses


@dataclass(frozen=True, eq=False)
class ViewTerms:
    """Per candidate view c and object-pose sample n: ``gain`` (C, N, E_F) the depth-rank weighted
    projected area of each frontier ellipsoid, ``seen`` (C, N, E_F) whether the view sees it (in the
    image and near the front of the depth order, ``view_terms``), ``occupied`` (C, N) the weighted
    occupied area summed."""

    gain: np.ndarray
    seen: np.ndarray
    occupied: np.ndarray

    @property
    def count(self) -> int:
        return int(self.gain.shape[0])

    def concat(self, other: ViewTerms) -> ViewTerms:
        """These views followed by ``other``'s (same samples and ellipsoids)."""
        return ViewTerms(
            np.concatenate([self.gain, other.gain]),
            np.concatenate([self.seen, other.seen]),
            np.concatenate([self.occupied, other.occupied]),
        )

    def plain_scores(self) -> np.ndarray:
        """Expected PB-NBV score (C,) of each view alone (no teammate)."""
        return (self.gain.sum(axis=2) - self.occupied).mean(axis=1)  # type: ignore[no-any-return]

    def marginal_scores(self, observed: np.ndarray) -> np.ndarray:
        """Expected score (C,) of each view when the frontier ellipsoids ``observed`` (N, E_F) bool are
        already seen by teammates in that sample."""
        fresh = np.where(observed[None], 0.0, self.gain).sum(axis=2)
        return (fresh - self.occupied).mean(axis=1)  # type: ignore[no-any-return]


def view_terms(
    T_world_cam: np.ndarray,
    T_world_obj: np.ndarray,
    frontier: Ellipsoids,
    occupied: Ellipsoids,
    cam: Camera,
    alpha: float,
    *,
    exact_clipping: bool = True,
    seen_min_area_px: float = 0.0,
    seen_min_weight: float = 0.25,
) -> ViewTerms:
    """``ViewTerms`` of cameras T_world_cam (C, 4, 4) against object poses T_world_obj (N, 4, 4); a
    frontier ellipsoid is seen when its projected area exceeds ``seen_min_area_px`` and its depth-rank
    weight is at least ``seen_min_weight`` (the score's own stand-in for not being occluded)."""
    C, N, E_F = T_world_cam.shape[0], T_world_obj.shape[0], frontier.count
    ell = Ellipsoids(
        np.concatenate([frontier.centers, occupied.centers]),
        np.concatenate([frontier.shape, occupied.shape]),
        np.concatenate([frontier.dual, occupied.dual]),
    )
    if ell.count == 0 or C == 0:
        return ViewTerms(np.zeros((C, N, E_F)), np.zeros((C, N, E_F), dtype=bool), np.zeros((C, N)))
    T = relative_poses(T_world_cam, T_world_obj).reshape(C * N, 4, 4)
    proj = project(T, ell, cam, exact_clipping)
    w = depth_rank_weights(proj.depth_m, proj.behind, alpha)
    weighted = w * proj.area
    seen = (proj.area[:, :E_F] > seen_min_area_px) & (w[:, :E_F] >= seen_min_weight)
    return ViewTerms(
        weighted[:, :E_F].reshape(C, N, E_F),
        seen.reshape(C, N, E_F),
        weighted[:, E_F:].sum(axis=1).reshape(C, N),
    )


def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (P,) of points (P, 2) to the segment a-b (a, b (2,)); a point-distance when a == b."""
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    rel = np.asarray(points, dtype=float) - a
    den = float(d @ d)
    t = np.clip(rel @ d / den, 0.0, 1.0) if den > 0.0 else np.zeros(rel.shape[0])
    return np.hypot(*(rel - t[:, None] * d).T)  # type: ignore[no-any-return]


def paths_to(points_xy: np.ndarray, start_xy: np.ndarray, target_xy: np.ndarray) -> np.ndarray:
    """Distance (P,) of ``target_xy`` (2,) to each straight path start_xy (2,) -> points_xy[p] (P, 2)."""
    d = points_xy - start_xy
    rel = target_xy - start_xy
    den = np.einsum("pi,pi->p", d, d)
    t = np.clip(np.divide(d @ rel, den, out=np.zeros_like(den), where=den > 0.0), 0.0, 1.0)
    return np.hypot(*(rel[None] - t[:, None] * d).T)  # type: ignore[no-any-return]


@dataclass(frozen=True, eq=False)
class Teammates:
    """What robot r must keep clear of: ``paths`` -- (start_xy (2,), goal_xy (2,)) of every robot already
    planned -- and ``waiting`` -- current xy (2,) of every robot not yet planned."""

    paths: Sequence[tuple[np.ndarray, np.ndarray]]
    waiting: Sequence[np.ndarray]


def clear_mask(xy: np.ndarray, start_xy: np.ndarray, mates: Teammates, separation_m: float) -> np.ndarray:
    """Boolean (C,): candidates xy (C, 2) of a robot at ``start_xy`` (2,) that keep the separation
    rules (module docstring) against ``mates``."""
    ok = np.ones(xy.shape[0], dtype=bool)
    if separation_m <= 0.0:
        return ok
    for a, b in mates.paths:
        ok &= segment_distance(xy, a, b) >= separation_m
    for w in mates.waiting:
        keep = min(separation_m, float(np.hypot(*(w - start_xy))))
        ok &= paths_to(xy, start_xy, w) >= keep
    return ok


@dataclass(frozen=True, eq=False)
class JointProblem:
    """A joint choice on fixed candidates: ``terms`` of the C candidates, their base positions ``xy``
    (C, 2), ``allowed`` (R, C) what each robot may select on its own (reach, overlap), the robots'
    ``start_xy`` (R, 2), ``separation_m``; ``travel`` (R, C) breaks ties (least travel first)."""

    terms: ViewTerms
    xy: np.ndarray
    allowed: np.ndarray
    start_xy: np.ndarray
    separation_m: float
    travel: np.ndarray

    @property
    def n_robots(self) -> int:
        return int(self.allowed.shape[0])

    def teammates(self, order: Sequence[int], choice: Sequence[int]) -> Teammates:
        """The teammates of robot ``order[len(choice)]`` once the first robots of ``order`` chose
        candidates ``choice``."""
        p = len(choice)
        paths = [(self.start_xy[order[i]], self.xy[choice[i]]) for i in range(p)]
        return Teammates(paths, [self.start_xy[order[i]] for i in range(p + 1, len(order))])

    def selectable(self, order: Sequence[int], choice: Sequence[int]) -> np.ndarray:
        """Boolean (C,): what robot ``order[len(choice)]`` may choose after ``choice``."""
        r = order[len(choice)]
        mates = self.teammates(order, choice)
        return self.allowed[r] & clear_mask(self.xy, self.start_xy[r], mates, self.separation_m)

    def observed(self, choice: Sequence[int]) -> np.ndarray:
        """Frontier ellipsoids (N, E_F) bool seen by any of the views ``choice``."""
        seen = self.terms.seen
        if not choice:
            return np.zeros(seen.shape[1:], dtype=bool)
        return np.asarray(seen[list(choice)].any(axis=0))
