"""The planner facade: one planning step, readable top to bottom (generator -> filter -> evaluator ->
selector).

1. Candidates on the uncertainty-adaptive ellipse (or ring) around the basis belief: the predictive
   belief, or the CURRENT belief for ``nonpredictive`` (that policy runs the whole mc pipeline --
   candidates and scoring -- on the current belief, i.e. without propagating to execution time);
   kept within the depth camera's range by ``config.range_rule`` (``planner.sensor_range``).
2. Reachability under the unicycle limits.
3. For the scoring policies: the ellipsoid proxy of the map, then the PB-NBV score of every feasible
   candidate averaged over the SAME N object-pose samples (``mean``: the single mean pose).
4. Selection by the policy; if nothing is feasible, the documented fallback move (``reachability``:
   toward the chosen candidate, the camera turned toward the object), flagged ``degraded`` -- never an
   exception.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from estimator.belief import Belief
from mapping.geometry import planar_T, planar_T_batch
from planner.candidates import camera_poses, candidate_poses
from planner.config import PlannerConfig, Policy
from planner.errors import InvalidInputError
from planner.policies import PolicySpec, Selection, policy_spec
from planner.proxy import EllipsoidProxy, MapView, ProxyResult, VoxelSets
from planner.reachability import fallback_pose, feasible_mask, travel_cost
from planner.score import expected_overlap, expected_scores
from planner.sensor_range import RangeRule, object_extent_m, usable_range_m
from planner.threads import single_threaded_blas
from planner.visibility import visible_frontier_mask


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
    #: The object poses (S, 3) ``(x_m, y_m, yaw_rad)`` the expected scores averaged over (with pose
    #: tracking: the map poses), S <= ``n_samples`` (one when every draw was the same pose); empty for
    #: a policy that does not score. What a viewer draws as the Monte Carlo samples.
    samples: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), compare=False)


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


def _check_belief(belief: Any, name: str) -> Belief:
    if not isinstance(belief, Belief):
        raise InvalidInputError(f"{name} must be an estimator Belief, got {type(belief).__name__}")
    return belief


def _timing(proxy: ProxyResult | None, t0: float, t1: float, t2: float, t3: float) -> dict[str, float]:
    """Milliseconds per stage from the stage boundaries (perf_counter seconds) and the proxy's own."""
    fit_ms = proxy.clustering_ms + proxy.ellipsoids_ms if proxy is not None else 0.0
    return {
        "candidates": 1e3 * (t1 - t0),
        "clustering": proxy.clustering_ms if proxy is not None else 0.0,
        "ellipsoids": proxy.ellipsoids_ms if proxy is not None else 0.0,
        "scoring": max(0.0, 1e3 * (t2 - t1) - fit_ms),
        "total": 1e3 * (t3 - t0),
    }


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only float copy of ``a`` (a result's arrays are shared with its readers)."""
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


def _check_seed(rng_seed: Any) -> None:
    if rng_seed is not None and (
        isinstance(rng_seed, bool) or not isinstance(rng_seed, int | np.integer) or rng_seed < 0
    ):
        raise InvalidInputError(f"rng_seed must be None or an integer >= 0, got {rng_seed!r}")


@dataclass(frozen=True, eq=False)
class _Samples:
    """Object-pose samples the candidates are scored against: ``poses`` (N, 3) (x_m, y_m, yaw_rad) and
    the same as T_world_obj (N, 4, 4); ``drawn`` = N asked."""

    T_world_obj: np.ndarray
    drawn: int
    poses: np.ndarray


class Planner:
    """Next-best-view planner. Keeps only warm-start state for clustering (``reset()`` clears it)."""

    def __init__(self, config: PlannerConfig | None = None, proxy: EllipsoidProxy | None = None) -> None:
        """``proxy`` replaces the map proxy ``EllipsoidProxy.from_config(config)`` would build."""
        self.config = config if config is not None else PlannerConfig()
        self._proxy = proxy if proxy is not None else EllipsoidProxy.from_config(self.config)

    def reset(self) -> None:
        """Forget the warm-start state (a new episode)."""
        self._proxy.reset()

    def plan(
        self,
        voxel_map: MapView | VoxelSets,
        current: Belief,
        predicted: Belief,
        robot_pose: tuple[float, float, float],
        limits: tuple[float, float],
        dt: float,
        *,
        rng_seed: int | None = None,
        policy: Policy | str | None = None,
    ) -> PlanResult:
        """Choose the viewpoint to execute at the time of ``predicted`` (see the module docstring).

        ``voxel_map`` is a map (``MapView``) or its ``VoxelSets`` (the same computation);
        ``robot_pose`` (x_m, y_m, yaw_rad), ``limits`` (v_max_mps, omega_max_radps), ``dt`` (s);
        ``rng_seed`` seeds the Monte Carlo samples and the random policy (None: ``config.seed``);
        ``policy`` overrides ``config.policy``. Bad input raises ``InvalidInputError`` / ``ConfigError``
        (both ``PlannerError``) and leaves the planner unchanged.
        """
        sets = voxel_map if isinstance(voxel_map, VoxelSets) else VoxelSets.from_map(voxel_map)
        cfg = self.config
        pol = Policy.parse(policy if policy is not None else cfg.policy)
        pose, v_max, w_max, dt_s = _check_step(robot_pose, limits, dt)
        _check_belief(current, "current")
        _check_belief(predicted, "predicted")
        _check_seed(rng_seed)
        spec = policy_spec(pol)
        basis = self._with_threshold(current if spec.basis == "current" else predicted)
        rng = np.random.default_rng(cfg.seed if rng_seed is None else int(rng_seed))
        with single_threaded_blas():
            return self._plan(sets, basis, spec, pose, (v_max, w_max), dt_s, rng)

    #: ``plan`` on voxel centre sets instead of a map (``plan`` accepts either).
    plan_sets = plan

    def _with_threshold(self, belief: Belief) -> Belief:
        return belief.with_min_speed(self.config.min_speed_mps)

    def _plan(
        self,
        sets: VoxelSets,
        basis: Belief,
        spec: PolicySpec,
        pose: tuple[float, float, float],
        limits: tuple[float, float],
        dt_s: float,
        rng: np.random.Generator,
    ) -> PlanResult:
        t0 = time.perf_counter()
        # 1-2. candidates around the basis belief, and which of them the robot can reach
        xy, yaw, T_world_cam = self._candidates(sets, basis)
        feasible = feasible_mask(xy, yaw, pose, *limits, dt_s)
        travel = travel_cost(xy, yaw, pose)
        # with nothing reachable every candidate is considered, to choose where to head (fallback)
        allowed = feasible if feasible.any() else np.ones_like(feasible)
        t1 = time.perf_counter()
        # 3. the map proxy and the expected score of every allowed candidate (scoring policies only)
        scores, selectable, samples, proxy = self._score(sets, basis, spec, xy, T_world_cam, allowed, rng)
        t2 = time.perf_counter()
        # 4. selection, then the fallback move when nothing was reachable
        # registration-aware: a scored policy selects only among candidates with enough expected overlap
        index = spec.select(Selection(scores, selectable, travel, xy, basis.position, rng))
        candidates = tuple(
            Candidate(
                (float(xy[i, 0]), float(xy[i, 1]), float(yaw[i])),
                T_world_cam[i],
                bool(feasible[i]),
                float(scores[i]),
            )
            for i in range(self.config.n_candidates)
        )
        best, degraded, reason = candidates[index], False, ""
        if not feasible.any():
            best = self._fallback(pose, candidates[index], basis.position, limits, dt_s, samples, proxy)
            degraded = True
            reason = (
                f"no candidate reachable within v_max*dt={limits[0] * dt_s:.3g} m and "
                f"omega_max*dt={limits[1] * dt_s:.3g} rad; moving toward candidate {index} as far as "
                "allowed, camera turned toward the object"
            )
        elif proxy is not None and proxy.frontier.count + proxy.occupied.count == 0:
            degraded, reason = (
                True,
                "map has no frontier or occupied voxels: every score is 0, chose the least travel",
            )
        timing = _timing(proxy, t0, t1, t2, time.perf_counter())
        return PlanResult(
            best,
            index,
            best.score,
            candidates,
            timing,
            degraded,
            reason,
            spec.name,
            samples.drawn,
            samples.poses,
        )

    def _candidates(self, sets: VoxelSets, basis: Belief) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Candidate base positions (C, 2), yaws (C,) and read-only camera poses T_world_cam (C, 4, 4)."""
        cfg = self.config
        xy, yaw = candidate_poses(
            basis.position,
            basis.heading_rad,
            basis.position_cov,
            cfg.n_candidates,
            cfg.r_off_m,
            cfg.kappa,
            cfg.candidate_shape,
            max_radius_m=self._max_radius(sets),
            limit="clip" if cfg.range_rule == RangeRule.CLIP else "cap",
        )
        T_world_cam = camera_poses(xy, yaw, cfg.camera.T_base_cam)
        T_world_cam.setflags(write=False)
        return xy, yaw, T_world_cam

    def _score(
        self,
        sets: VoxelSets,
        basis: Belief,
        spec: PolicySpec,
        xy: np.ndarray,
        T_world_cam: np.ndarray,
        allowed: np.ndarray,
        rng: np.random.Generator,
    ) -> tuple[np.ndarray, np.ndarray, _Samples, ProxyResult | None]:
        """Expected scores (C,) (nan where not scored), the selectable mask (C,), the samples and the
        proxy (None for a policy that does not score)."""
        cfg = self.config
        scores = np.full(cfg.n_candidates, np.nan)
        if not spec.scores:
            return scores, allowed, _Samples(np.zeros((0, 4, 4)), 0, np.zeros((0, 3))), None
        if cfg.visible_frontier_only:
            sets = _visible_sets(sets, xy, basis.position, cfg.camera)
        proxy = self._proxy.fit(sets)
        samples = self._samples(basis, spec, rng)
        scores[allowed] = self._expected(T_world_cam[allowed], samples, proxy)
        selectable = allowed
        if cfg.min_overlap > 0.0:
            selectable = self._overlapping(T_world_cam, allowed, samples, proxy)
        return scores, selectable, samples, proxy

    def _max_radius(self, sets: VoxelSets) -> float:
        """The candidates' largest distance from the centre (m): d_max for cap/clip, else unlimited."""
        if self.config.range_rule not in (RangeRule.CAP, RangeRule.CLIP):
            return math.inf
        extent = object_extent_m(sets.frontier, sets.occupied, sets.resolution_m)
        return usable_range_m(self.config.camera, extent, sets.resolution_m)

    @property
    def _range_m(self) -> float | None:
        """The depth the score counts up to (``factor`` rule), None for the paper's score."""
        cfg = self.config
        return cfg.camera.max_depth_m if cfg.range_rule == RangeRule.FACTOR else None

    def _samples(self, basis: Belief, spec: PolicySpec, rng: np.random.Generator) -> _Samples:
        """Object poses at execution time: N samples of the basis belief (common to every candidate), or
        its mean alone for ``mean``. The heading of each comes from its velocity (low-speed rule)."""
        if basis.pose_tracking:  # the map sits at the map pose (object pose + anchor): sample that
            poses = (
                basis.map_pose()[None, :]
                if spec.poses == "mean"
                else basis.sample_map_poses(self.config.n_samples, rng)
            )
            n_drawn = poses.shape[0]
            if np.all(poses == poses[0]):
                poses = poses[:1]
            return _Samples(planar_T_batch(poses[:, :2], poses[:, 2]), n_drawn, _frozen(poses))
        if spec.poses == "mean":
            states = basis.mean[None, :]
        else:
            states = basis.sample(rng, self.config.n_samples)
        drawn = states.shape[0]
        if np.all(states == states[0]):  # zero covariance: every sample IS the mean; score it once, so
            states = states[:1]  # that mc equals mean exactly instead of up to rounding
        headings = basis.sample_headings(states)
        poses = _frozen(np.column_stack([states[:, :2], headings]))
        return _Samples(planar_T_batch(states[:, :2], headings), drawn, poses)

    def _overlapping(
        self, T_world_cam: np.ndarray, allowed: np.ndarray, samples: _Samples, proxy: ProxyResult
    ) -> np.ndarray:
        """Registration-aware selection: the allowed candidates whose expected overlap with the known
        surface reaches ``min_overlap`` (all allowed ones when none does, or the map has no surface)."""
        if proxy.occupied.count == 0:
            return allowed
        overlap = np.zeros(len(allowed))
        overlap[allowed] = self._over_samples(expected_overlap, T_world_cam[allowed], samples, proxy)
        keep = allowed & (overlap >= self.config.min_overlap)
        return keep if keep.any() else allowed

    def _expected(self, T_world_cam: np.ndarray, samples: _Samples, proxy: ProxyResult) -> np.ndarray:
        """Monte Carlo expected score (C,) of cameras T_world_cam (C, 4, 4) over the samples."""
        return self._over_samples(expected_scores, T_world_cam, samples, proxy).mean(axis=1)

    def _over_samples(
        self, fn: Callable[..., np.ndarray], T_world_cam: np.ndarray, samples: _Samples, proxy: ProxyResult
    ) -> np.ndarray:
        """``fn`` (``expected_scores`` or ``expected_overlap``) of cameras T_world_cam (C, 4, 4) against
        every sample and the proxy's ellipsoids, with this planner's camera, alpha and clipping."""
        cfg = self.config
        return fn(
            T_world_cam,
            samples.T_world_obj,
            proxy.frontier,
            proxy.occupied,
            cfg.camera,
            cfg.alpha,
            exact_clipping=cfg.exact_clipping,
            range_m=self._range_m,
        )

    def _fallback(
        self,
        pose: tuple[float, float, float],
        target: Candidate,
        object_xy: np.ndarray,
        limits: tuple[float, float],
        dt_s: float,
        samples: _Samples,
        proxy: ProxyResult | None,
    ) -> Candidate:
        """The reachable move toward ``target``, the camera turned toward ``object_xy`` (2,) (the basis
        belief's centre; ``reachability.fallback_pose``), scored like the rest."""
        x, y, yaw = fallback_pose(pose, np.array(target.base_pose[:2]), object_xy, *limits, dt_s)
        T = camera_poses(np.array([[x, y]]), np.array([yaw]), self.config.camera.T_base_cam)
        score = float(self._expected(T, samples, proxy)[0]) if proxy is not None else math.nan
        return Candidate((x, y, yaw), T[0], True, score)


def _visible_sets(sets: VoxelSets, xy: np.ndarray, center: np.ndarray, camera: Any) -> VoxelSets:
    """``sets`` without the frontier voxels no candidate at ``xy`` (C, 2) around ``center`` can see."""
    radii = np.hypot(xy[:, 0] - center[0], xy[:, 1] - center[1])
    keep = visible_frontier_mask(
        sets.frontier, camera, float(radii.min()), float(radii.max()), sets.resolution_m
    )
    return sets if keep.all() else VoxelSets(sets.frontier[keep], sets.occupied, sets.resolution_m)
