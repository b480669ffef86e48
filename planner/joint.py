"""Joint view planning: several robots, one target (``docs/multi-robot.md``).

One planning step for R robots sharing one map and one belief, readable top to bottom:

1. The candidates of ``Planner`` (they depend only on the basis belief), each robot's reach over them.
2. For the scoring policies: the map proxy ONCE, the SAME Monte Carlo samples, and per candidate and
   sample the weighted area of every frontier ellipsoid (``joint_score.view_terms``).
3. Robots choose in turn, by their best single expected score (highest first): each takes the
   policy's choice among its reachable candidates clear of its teammates (``joint_score.clear_mask``),
   scored with the frontier its predecessors would see removed, sample by sample.
4. A robot with no reachable clear candidate gets the fallback move toward its best clear candidate
   (or stays, turning, when that move would cross a teammate), flagged ``degraded`` with the reason.

With one robot the result IS ``Planner.plan``'s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from estimator.belief import Belief
from planner.candidates import camera_poses, candidate_poses
from planner.config import Policy
from planner.ellipsoids import Ellipsoids
from planner.joint_score import JointProblem, Teammates, ViewTerms, clear_mask, view_terms
from planner.joint_search import refine
from planner.joint_types import JointConfig, JointPlan, RobotPlan, RobotState, check_robots
from planner.planner import Candidate, Planner, PlanResult, _check_belief, _check_seed
from planner.policies import PolicySpec, Selection, policy_spec
from planner.proxy import MapView, VoxelSets
from planner.reachability import fallback_pose, feasible_mask, travel_cost
from planner.score import expected_overlap
from planner.sensor_range import RangeRule
from planner.threads import single_threaded_blas


@dataclass(frozen=True, eq=False)
class _Step:
    """What every robot of one step shares: candidates (xy (C, 2), yaw (C,), T_world_cam (C, 4, 4)),
    the view terms (None unscored), the plain scores (C,), overlap-selectable mask (C,), the samples
    (N, 4, 4) and how many were drawn, and the proxy's ellipsoids."""

    xy: np.ndarray
    yaw: np.ndarray
    T_world_cam: np.ndarray
    terms: ViewTerms | None
    plain: np.ndarray
    overlap_ok: np.ndarray
    T_world_obj: np.ndarray
    n_drawn: int
    empty_map: bool
    frontier: Ellipsoids
    occupied: Ellipsoids
    center: np.ndarray  # (2,) the basis belief's position: where a fallback camera looks


class JointPlanner:
    """Joint planning over a ``Planner`` (its config, map proxy and warm-start state are shared)."""

    def __init__(self, planner: Planner | None = None, joint: JointConfig | None = None) -> None:
        self.planner = planner if planner is not None else Planner()
        self.joint = joint if joint is not None else JointConfig()

    def reset(self) -> None:
        """Forget the warm-start state (a new episode)."""
        self.planner.reset()

    def plan(
        self,
        voxel_map: MapView | VoxelSets,
        current: Belief,
        predicted: Belief,
        robots: Sequence[RobotState],
        dt: float,
        *,
        rng_seed: int | None = None,
        policy: Policy | str | None = None,
    ) -> JointPlan:
        """One joint step (module docstring); arguments as ``Planner.plan`` with ``robots`` instead of
        one pose and limits. Bad input raises ``InvalidInputError`` (a ``PlannerError``)."""
        team = check_robots(robots, dt)
        if len(team) == 1:  # exactly today's planner
            t0 = time.perf_counter()
            r = team[0]
            one = self.planner.plan(
                voxel_map, current, predicted, r.pose, r.limits, dt, rng_seed=rng_seed, policy=policy
            )
            timing = {**one.timing_ms, "total": 1e3 * (time.perf_counter() - t0)}
            return JointPlan(
                (RobotPlan(r.robot_id, one, 0, one.expected_score),),
                (r.robot_id,),
                one.expected_score,
                one.degraded,
                f"{r.robot_id}: {one.degraded_reason}" if one.degraded else "",
                timing,
            )
        sets = voxel_map if isinstance(voxel_map, VoxelSets) else VoxelSets.from_map(voxel_map)
        cfg = self.planner.config
        spec = policy_spec(Policy.parse(policy if policy is not None else cfg.policy))
        _check_belief(current, "current")
        _check_belief(predicted, "predicted")
        _check_seed(rng_seed)
        basis = self.planner._with_threshold(current if spec.basis == "current" else predicted)
        rng = np.random.default_rng(cfg.seed if rng_seed is None else int(rng_seed))
        with single_threaded_blas():
            return self._plan(sets, basis, spec, team, float(dt), rng)

    def _shared(
        self, sets: VoxelSets, basis: Belief, spec: PolicySpec, rng: np.random.Generator
    ) -> tuple[_Step, dict[str, float]]:
        """Candidates, proxy, samples and view terms of this step (the part every robot shares)."""
        cfg, t0 = self.planner.config, time.perf_counter()
        xy, yaw = candidate_poses(
            basis.position, basis.heading_rad, basis.position_cov,
            cfg.n_candidates, cfg.r_off_m, cfg.kappa, cfg.candidate_shape,
            max_radius_m=self.planner._max_radius(sets),
            limit="clip" if cfg.range_rule == RangeRule.CLIP else "cap",
        )  # fmt: skip
        T_world_cam = camera_poses(xy, yaw, cfg.camera.T_base_cam)
        T_world_cam.setflags(write=False)
        n = cfg.n_candidates
        none = Ellipsoids.empty()
        step = _Step(
            xy, yaw, T_world_cam, None, np.full(n, np.nan), np.ones(n, bool), np.zeros((0, 4, 4)), 0, False,
            none, none, basis.position,
        )  # fmt: skip
        times = {"candidates": 1e3 * (time.perf_counter() - t0), "clustering": 0.0, "ellipsoids": 0.0}
        if not spec.scores:
            return step, times
        if cfg.visible_frontier_only:
            from planner.planner import _visible_sets

            sets = _visible_sets(sets, xy, basis.position, cfg.camera)
        proxy = self.planner._proxy.fit(sets)
        samples = self.planner._samples(basis, spec, rng)
        terms = view_terms(
            T_world_cam, samples.T_world_obj, proxy.frontier, proxy.occupied, cfg.camera, cfg.alpha,
            exact_clipping=cfg.exact_clipping, seen_min_area_px=self.joint.seen_min_area_px,
            seen_min_weight=self.joint.seen_min_weight,
        )  # fmt: skip
        overlap_ok = np.ones(n, dtype=bool)
        if cfg.min_overlap > 0.0 and proxy.occupied.count > 0:
            overlap = expected_overlap(
                T_world_cam, samples.T_world_obj, proxy.frontier, proxy.occupied, cfg.camera, cfg.alpha,
                exact_clipping=cfg.exact_clipping,
            )  # fmt: skip
            overlap_ok = overlap >= cfg.min_overlap
        empty = proxy.frontier.count + proxy.occupied.count == 0
        step = _Step(
            xy, yaw, T_world_cam, terms, terms.plain_scores(), overlap_ok, samples.T_world_obj, samples.drawn,
            empty, proxy.frontier, proxy.occupied, basis.position,
        )  # fmt: skip
        times.update(clustering=proxy.clustering_ms, ellipsoids=proxy.ellipsoids_ms)
        return step, times

    def _plan(
        self,
        sets: VoxelSets,
        basis: Belief,
        spec: PolicySpec,
        team: tuple[RobotState, ...],
        dt_s: float,
        rng: np.random.Generator,
    ) -> JointPlan:
        t0 = time.perf_counter()
        step, times = self._shared(sets, basis, spec, rng)
        t1 = time.perf_counter()
        feasible = np.stack([feasible_mask(step.xy, step.yaw, r.pose, *r.limits, dt_s) for r in team])
        order = _order(step, feasible, spec)
        plans = self._sequence(step, team, feasible, order, spec, basis.position, dt_s, rng, None)
        if (
            self.joint.refine_passes
            and step.terms is not None
            and not any(p.degraded for p in plans.values())
        ):
            problem = JointProblem(
                step.terms, step.xy, np.stack([_allowed(f, step) for f in feasible]),
                np.array([r.pose[:2] for r in team]), self.joint.separation_m,
                np.stack([travel_cost(step.xy, step.yaw, r.pose) for r in team]),
            )  # fmt: skip
            greedy_choice = tuple(plans[r].best_index for r in order)
            better, _ = refine(problem, order, greedy_choice, self.joint.refine_passes, self.joint.restarts)
            if better != greedy_choice:
                plans = self._sequence(step, team, feasible, order, spec, basis.position, dt_s, rng, better)
        t2 = time.perf_counter()
        timing = {**times, "scoring": max(0.0, 1e3 * (t1 - t0) - sum(times.values())),
                  "selection": 1e3 * (t2 - t1), "total": 1e3 * (time.perf_counter() - t0)}  # fmt: skip
        robots = tuple(
            RobotPlan(
                team[r].robot_id,
                replace(plans[r], timing_ms=timing),
                order.index(r),
                _single(step, feasible[r]),
            )
            for r in range(len(team))
        )
        reasons = [f"{p.robot_id}: {p.plan.degraded_reason}" for p in robots if p.plan.degraded]
        joint = float(sum(p.plan.expected_score for p in robots)) if spec.scores else math.nan
        return JointPlan(
            robots, tuple(team[r].robot_id for r in order), joint, bool(reasons), "; ".join(reasons), timing
        )

    def _sequence(
        self,
        step: _Step,
        team: tuple[RobotState, ...],
        feasible: np.ndarray,
        order: list[int],
        spec: PolicySpec,
        center_xy: np.ndarray,
        dt_s: float,
        rng: np.random.Generator,
        forced: tuple[int, ...] | None,
    ) -> dict[int, PlanResult]:
        """Every robot's plan in ``order``, each given the ones before it (``forced``: the candidate of
        each position, already known to be admissible)."""
        observed = np.zeros(step.terms.seen.shape[1:], dtype=bool) if step.terms is not None else None
        paths: list[tuple[np.ndarray, np.ndarray]] = []
        plans: dict[int, PlanResult] = {}
        for rank, r in enumerate(order):
            mates = Teammates(list(paths), [np.array(team[q].pose[:2]) for q in order[rank + 1 :]])
            pick = forced[rank] if forced is not None else None
            result, seen = self._choose(
                step, team[r], feasible[r], mates, spec, center_xy, dt_s, rng, observed, pick
            )
            if seen is not None and observed is not None:
                observed = observed | seen
            paths.append((np.array(team[r].pose[:2]), np.array(result.best.base_pose[:2])))
            plans[r] = result
        return plans

    def _choose(
        self,
        step: _Step,
        robot: RobotState,
        feasible: np.ndarray,
        mates: Teammates,
        spec: PolicySpec,
        center_xy: np.ndarray,
        dt_s: float,
        rng: np.random.Generator,
        observed: np.ndarray | None,
        forced: int | None,
    ) -> tuple[PlanResult, np.ndarray | None]:
        """One robot's choice given its teammates, and the frontier (N, E_F) its view would see."""
        clear = clear_mask(step.xy, np.array(robot.pose[:2]), mates, self.joint.separation_m)
        scores = (
            step.terms.marginal_scores(observed)
            if step.terms is not None and observed is not None
            else step.plain
        )
        allowed = _allowed(feasible, step)
        # only a reachable candidate is a choice: with none reachable ``allowed`` is every candidate
        # (where to head), and the robot gets the fallback below, as the single planner does
        selectable = allowed & clear & feasible
        travel = travel_cost(step.xy, step.yaw, robot.pose)
        shown = np.where(allowed, scores, np.nan)
        candidates = tuple(
            Candidate(
                (float(step.xy[i, 0]), float(step.xy[i, 1]), float(step.yaw[i])),
                step.T_world_cam[i], bool(feasible[i]), float(shown[i]),
            )
            for i in range(step.xy.shape[0])
        )  # fmt: skip
        if selectable.any():
            if forced is not None and selectable[forced]:  # the refined tuple: admissible by construction
                index = forced
            else:
                index = spec.select(Selection(scores, selectable, travel, step.xy, center_xy, rng))
            best, seen = candidates[index], step.terms.seen[index] if step.terms is not None else None
            reason = "map has no frontier or occupied voxels: every score is 0" if step.empty_map else ""
        else:  # head for the best clear candidate (any candidate when none is clear)
            toward = clear if clear.any() else np.ones_like(clear)
            index = spec.select(Selection(scores, toward, travel, step.xy, center_xy, rng))
            best, reason = self._fallback(step, robot, candidates[index], mates, dt_s, bool(feasible.any()))
            seen = None
            if step.terms is not None and observed is not None:
                terms = self._terms(step, best.T_world_cam[None])
                best = replace(best, score=float(terms.marginal_scores(observed)[0]))
                seen = terms.seen[0]
        result = PlanResult(
            best, index, best.score, candidates, {}, bool(reason), reason, spec.name, step.n_drawn
        )
        return result, seen

    def _fallback(
        self,
        step: _Step,
        robot: RobotState,
        target: Candidate,
        mates: Teammates,
        dt_s: float,
        reachable: bool,
    ) -> tuple[Candidate, str]:
        """The reachable move toward ``target`` (unscored), or staying (turned) when it is not clear."""
        v_max, w_max = robot.limits
        x, y, yaw = fallback_pose(robot.pose, np.array(target.base_pose[:2]), step.center, v_max, w_max, dt_s)
        if reachable:
            why = "every reachable candidate is within the separation of a teammate's path"
        else:
            why = (
                f"no candidate reachable within v_max*dt={v_max * dt_s:.3g} m"
                f" and omega_max*dt={w_max * dt_s:.3g} rad"
            )
        if clear_mask(np.array([[x, y]]), np.array(robot.pose[:2]), mates, self.joint.separation_m)[0]:
            why += "; moving toward the best clear candidate as far as allowed"
        else:
            x, y = robot.pose[0], robot.pose[1]
            why += "; the move toward the best clear candidate is not clear either: staying, turned"
        T = camera_poses(np.array([[x, y]]), np.array([yaw]), self.planner.config.camera.T_base_cam)
        return Candidate((float(x), float(y), float(yaw)), T[0], True, math.nan), why

    def _terms(self, step: _Step, T_world_cam: np.ndarray) -> ViewTerms:
        cfg = self.planner.config
        return view_terms(
            T_world_cam, step.T_world_obj, step.frontier, step.occupied, cfg.camera, cfg.alpha,
            exact_clipping=cfg.exact_clipping, seen_min_area_px=self.joint.seen_min_area_px,
            seen_min_weight=self.joint.seen_min_weight,
        )  # fmt: skip


def _allowed(feasible: np.ndarray, step: _Step) -> np.ndarray:
    """What a robot may select on its own: reachable and overlapping enough (all reachable when none
    overlaps); every candidate when none is reachable (to choose where to head)."""
    if not feasible.any():
        return np.ones_like(feasible)
    keep = feasible & step.overlap_ok
    return keep if keep.any() else feasible


def _order(step: _Step, feasible: np.ndarray, spec: PolicySpec) -> list[int]:
    """Planning order: best single expected score over its reachable candidates, highest first; robots
    with nothing reachable last; unscored policies and ties keep the given order."""
    R = feasible.shape[0]
    if not spec.scores:
        return list(range(R))
    best = [
        float(np.max(step.plain[_allowed(feasible[r], step)])) if feasible[r].any() else -np.inf
        for r in range(R)
    ]
    return sorted(range(R), key=lambda r: -best[r])


def _single(step: _Step, feasible: np.ndarray) -> float:
    """A robot's best single expected score over what it may select (nan for unscored policies)."""
    return float(np.max(step.plain[_allowed(feasible, step)])) if step.terms is not None else math.nan
