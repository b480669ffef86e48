"""The planner facade: one planning step, readable top to bottom (generator -> filter -> evaluator ->
selector).

1. Candidates on the uncertainty-adaptive ellipse (or ring) around the basis belief: the predictive
   belief, or the CURRENT belief for ``nonpredictive`` (that policy runs the whole mc pipeline --
   candidates and scoring -- on the current belief, i.e. without propagating to execution time).
2. Reachability under the unicycle limits.
3. For the scoring policies: the ellipsoid proxy of the map, then the PB-NBV score of every feasible
   candidate averaged over the SAME N object-pose samples (``mean``: the single mean pose).
4. Selection by the policy; if nothing is feasible, the documented fallback move (``reachability``),
   flagged ``degraded`` -- never an exception.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from estimator.belief import Belief
from mapping.geometry import planar_T, planar_T_batch
from planner.candidates import camera_poses, candidate_poses
from planner.config import PlannerConfig, Policy
from planner.errors import InvalidInputError
from planner.policies import SCORED, select_best, select_random, select_tracking
from planner.proxy import EllipsoidProxy, ProxyResult, VoxelSets
from planner.reachability import fallback_pose, feasible_mask, travel_cost
from planner.score import expected_scores
from planner.threads import single_threaded_blas


@dataclass(frozen=True)
class Candidate:
    """A candidate viewpoint: base pose (x_m, y_m, yaw_rad), optical-frame pose ``T_world_cam`` (4, 4),
    whether it is reachable this step, and its expected score (nan where not scored)."""

    base_pose: tuple[float, float, float]
    T_world_cam: np.ndarray
    feasible: bool
    score: float


@dataclass(frozen=True)
class PlanResult:
    """The chosen viewpoint and how it was chosen.

    ``best_index`` indexes ``candidates``; when ``degraded`` by an empty feasible set, ``best`` is the
    fallback move and ``best_index`` the candidate it heads for. ``timing_ms`` has the stages
    "candidates", "clustering", "ellipsoids", "scoring", "total".
    """

    best: Candidate
    best_index: int
    expected_score: float
    candidates: tuple[Candidate, ...]
    timing_ms: dict[str, float]
    degraded: bool
    degraded_reason: str
    policy: str
    n_samples: int


def object_pose(belief: Belief) -> np.ndarray:
    """Estimated object frame ``T_world_obj`` (4, 4): origin at the mean position, x along the nominal
    heading (``belief.heading_rad`` applies the low-speed rule). Used for map fusion and simulation."""
    x, y = belief.position
    return planar_T(float(x), float(y), belief.heading_rad)


def _check_step(
    robot_pose: Any, limits: Any, dt: float
) -> tuple[tuple[float, float, float], float, float, float]:
    try:
        pose = tuple(float(v) for v in robot_pose)
        v_max, w_max = (float(v) for v in limits)
        dt_s = float(dt)
    except (TypeError, ValueError):
        raise InvalidInputError(
            "robot_pose must be (x, y, yaw), limits (v_max, omega_max), dt a number"
        ) from None
    if len(pose) != 3 or not all(math.isfinite(v) for v in pose):
        raise InvalidInputError(
            f"robot_pose must be 3 finite numbers (x_m, y_m, yaw_rad), got {robot_pose!r}"
        )
    if not (math.isfinite(v_max) and math.isfinite(w_max) and v_max >= 0 and w_max >= 0):
        raise InvalidInputError(
            f"limits must be finite and >= 0 (v_max_mps, omega_max_radps), got {limits!r}"
        )
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise InvalidInputError(f"dt must be finite and > 0, got {dt!r}")
    return (pose[0], pose[1], pose[2]), v_max, w_max, dt_s


class Planner:
    """Next-best-view planner. Keeps only warm-start state for clustering (``reset()`` clears it)."""

    def __init__(self, config: PlannerConfig | None = None) -> None:
        self.config = config if config is not None else PlannerConfig()
        self._proxy = EllipsoidProxy(self.config)

    def reset(self) -> None:
        """Forget the warm-start state (a new episode)."""
        self._proxy.reset()

    def _basis(self, belief: Belief) -> Belief:
        if not isinstance(belief, Belief):
            raise InvalidInputError(f"expected an estimator Belief, got {type(belief).__name__}")
        if self.config.min_speed_mps is None:
            return belief
        return replace(belief, min_speed_mps=self.config.min_speed_mps)

    def plan(
        self,
        voxel_map: Any,
        current: Belief,
        predicted: Belief,
        robot_pose: tuple[float, float, float],
        limits: tuple[float, float],
        dt: float,
        *,
        rng_seed: int | None = None,
        policy: Policy | str | None = None,
    ) -> PlanResult:
        """Choose the viewpoint to execute at the time of ``predicted`` (see the module docstring)."""
        return self.plan_sets(
            VoxelSets.from_map(voxel_map),
            current,
            predicted,
            robot_pose,
            limits,
            dt,
            rng_seed=rng_seed,
            policy=policy,
        )

    def plan_sets(
        self,
        sets: VoxelSets,
        current: Belief,
        predicted: Belief,
        robot_pose: tuple[float, float, float],
        limits: tuple[float, float],
        dt: float,
        *,
        rng_seed: int | None = None,
        policy: Policy | str | None = None,
    ) -> PlanResult:
        """``plan`` on voxel centre sets instead of a map (the same computation)."""
        with single_threaded_blas():
            return self._plan(sets, current, predicted, robot_pose, limits, dt, rng_seed, policy)

    def _plan(
        self,
        sets: VoxelSets,
        current: Belief,
        predicted: Belief,
        robot_pose: tuple[float, float, float],
        limits: tuple[float, float],
        dt: float,
        rng_seed: int | None,
        policy: Policy | str | None,
    ) -> PlanResult:
        cfg = self.config
        t_start = time.perf_counter()
        pol = Policy.parse(policy if policy is not None else cfg.policy)
        pose, v_max, w_max, dt_s = _check_step(robot_pose, limits, dt)
        basis = self._basis(current if pol is Policy.NONPREDICTIVE else predicted)
        self._basis(current if pol is not Policy.NONPREDICTIVE else predicted)  # validate both
        rng = np.random.default_rng(cfg.seed if rng_seed is None else rng_seed)

        # 1-2. candidates and reachability
        xy, yaw = candidate_poses(
            basis.position,
            basis.heading_rad,
            basis.position_cov,
            cfg.n_candidates,
            cfg.r_off_m,
            cfg.kappa,
            cfg.candidate_shape,
        )
        T_world_cam = camera_poses(xy, yaw, cfg.camera.T_base_cam)
        feasible = feasible_mask(xy, yaw, pose, v_max, w_max, dt_s)
        travel = travel_cost(xy, yaw, pose)
        t_cand = time.perf_counter()

        # 3. evaluation
        scores = np.full(cfg.n_candidates, np.nan)
        proxy: ProxyResult | None = None
        T_world_obj = np.zeros((0, 4, 4))
        n_samples = 0
        if pol in SCORED:
            proxy = self._proxy.fit(sets)
            states = basis.mean[None, :] if pol is Policy.MEAN else basis.sample(rng, cfg.n_samples)
            n_samples = states.shape[0]
            if np.all(states == states[0]):  # a zero covariance: every sample is the mean, score it once
                states = states[:1]
            T_world_obj = planar_T_batch(states[:, :2], basis.sample_headings(states))
            scored = feasible if feasible.any() else np.ones_like(feasible)
            scores[scored] = self._expected(T_world_cam[scored], T_world_obj, proxy)
        t_score = time.perf_counter()

        # 4. selection
        degraded, reason = False, ""
        allowed = feasible if feasible.any() else np.ones_like(feasible)
        if pol in SCORED:
            index = select_best(scores, allowed, travel)
        elif pol is Policy.TRACKING:
            index = select_tracking(xy, basis.position, allowed, travel)
        else:
            index = select_random(allowed, rng)
        candidates = tuple(
            Candidate(
                (float(xy[i, 0]), float(xy[i, 1]), float(yaw[i])),
                T_world_cam[i],
                bool(feasible[i]),
                float(scores[i]),
            )
            for i in range(cfg.n_candidates)
        )
        best = candidates[index]
        if not feasible.any():
            degraded = True
            reason = (
                f"no candidate reachable within v_max*dt={v_max * dt_s:.3g} m"
                f" and omega_max*dt={w_max * dt_s:.3g} rad;"
                f" moving toward candidate {index} as far as the limits allow"
            )
            fx, fy, fyaw = fallback_pose(pose, xy[index], float(yaw[index]), v_max, w_max, dt_s)
            T_fb = camera_poses(np.array([[fx, fy]]), np.array([fyaw]), cfg.camera.T_base_cam)
            fb_score = float(self._expected(T_fb, T_world_obj, proxy)[0]) if proxy is not None else math.nan
            best = Candidate((fx, fy, fyaw), T_fb[0], True, fb_score)
        elif proxy is not None and proxy.frontier.count + proxy.occupied.count == 0:
            degraded, reason = (
                True,
                "map has no frontier or occupied voxels: every score is 0, chose the least travel",
            )
        t_end = time.perf_counter()
        timing = {
            "candidates": 1e3 * (t_cand - t_start),
            "clustering": proxy.clustering_ms if proxy else 0.0,
            "ellipsoids": proxy.ellipsoids_ms if proxy else 0.0,
            "scoring": 1e3 * (t_score - t_cand)
            - (proxy.clustering_ms + proxy.ellipsoids_ms if proxy else 0.0),
            "total": 1e3 * (t_end - t_start),
        }
        return PlanResult(best, index, best.score, candidates, timing, degraded, reason, pol.value, n_samples)

    def _expected(
        self, T_world_cam: np.ndarray, T_world_obj: np.ndarray, proxy: ProxyResult | None
    ) -> np.ndarray:
        """Monte Carlo expected score (C,) over the given object-pose samples (N, 4, 4)."""
        assert proxy is not None
        per_sample = expected_scores(
            T_world_cam,
            T_world_obj,
            proxy.frontier,
            proxy.occupied,
            self.config.camera,
            self.config.alpha,
            exact_clipping=self.config.exact_clipping,
        )
        return per_sample.mean(axis=1)
