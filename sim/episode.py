"""THE closed-loop episode (one implementation for in-process runs and the Zenoh demo).

Time line (Δt = ``episode.dt_s``, t_k = k·Δt)::

    bootstrap  measurements at -B·Δt .. -Δt (the smoother starts with a velocity estimate)
    t_0        measurement z_0, initial depth view from the start pose, fused          -> iteration 0
    k = 1..K   plan at t_{k-1} for execution at t_k (PlanRequest(t_s=t_{k-1}, dt_s=Δt, ...))
               robot executes the chosen viewpoint (teleport: candidates are reachable by construction)
               object moves to t_k; measurement z_k -> estimator; depth rendered -> planner.integrate
               completeness measured in the TRUE and in the ESTIMATED object frame, and ALIGNED
               (the estimated-frame reconstruction rigidly aligned to the ground truth), and the
               shape metrics (F-score, Chamfer; sim.shape_episode) in the same three frames -> iteration k

With ``registration.mode = "on"`` the planner registers each frame to its map before fusing it and
sends accepted registrations to the estimator (``update_pose``). The reconstruction then lives in the
map frame; the estimated-frame completeness places it in the estimated object frame through the
estimator's anchor estimate (map pose relative to object pose) after the frame's updates. With it off
every number is what it was without registration.

Every random stream derives from ``seed`` through ``np.random.SeedSequence([seed, stream, ...])``:
trajectory, measurements, depth noise, one plan seed per iteration and the scenario (start azimuth
jitter, trajectory phase; used only when configured). The trajectory and the
measurements do not depend on the method, so all methods see the same object motion and the same
measurement realisations for one seed.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from mapping.geometry import invert_T, planar_T, transform_points, wrap_angle, yaw_of
from planner.reachability import within_reach
from sim.alignment import GroundTruthAligner
from sim.errors import SimConfigError
from sim.estimated_frame import EstimatedReconstruction
from sim.frame_stats import camera_geometry, run_stats
from sim.ground_truth import backproject_depth, load_ground_truth, sample_surface
from sim.measurements import Measurement, MeasurementSource
from sim.meshes import TargetMesh, load_target
from sim.metrics import RevealedVoxels, voxel_centers
from sim.ports import DepthFrame, EstimatorPort, PlannerPort, PlanRequest
from sim.registration_truth import MapTruth, outcome_counts
from sim.settings import SystemConfig
from sim.shape_episode import EpisodeShape, run_summary
from sim.trajectories import episode_time_range, make_trajectory
from sim.world import World

log = logging.getLogger(__name__)

_STREAM_TRAJECTORY, _STREAM_MEASUREMENT, _STREAM_DEPTH, _STREAM_PLAN, _STREAM_SCENARIO = 0, 1, 2, 3, 4

Progress = Callable[[int, int], None]


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, stream]))


def plan_seed(seed: int, iteration: int) -> int:
    """The ``rng_seed`` of the plan of ``iteration`` in the episode of ``seed`` (63-bit, JSON safe)."""
    state = np.random.SeedSequence([seed, _STREAM_PLAN, iteration]).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))


def _finite_or_none(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


@dataclass
class Scene:
    """A world and its ground truths (rendered views for completeness, mesh surface samples for the
    shape metrics), reusable across episodes with the same target and camera."""

    target: TargetMesh
    world: World
    gt_points: np.ndarray
    gt_cache_hit: bool
    gt_surface: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def close(self) -> None:
        self.world.close()


def make_scene(cfg: SystemConfig) -> Scene:
    """Load the target, build the pybullet world, load (or render and cache) the ground truth."""
    target = load_target(cfg.sim.target, cfg.sim.object_size_m, cfg.sim.up_axis)
    world = World(target, cfg.camera)
    gt, hit = load_ground_truth(
        target,
        cfg.camera,
        n_views=cfg.sim.gt_views,
        r_off_m=cfg.sim.gt_r_off_m,
        cache_dir=cfg.sim.cache_dir or None,
    )
    surface = sample_surface(target, cfg.sim.gt_surface_spacing_m)  # one fixed seed: one ground truth
    return Scene(target=target, world=world, gt_points=gt, gt_cache_hit=hit, gt_surface=surface)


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


def _belief_after(estimator: EstimatorPort, t_s: float, threshold: float | None) -> Any:
    """The belief at ``t_s`` once this frame's measurements are in (registration: its pose)."""
    return estimator.belief_at(t_s).with_min_speed(threshold)


def run_episode(
    cfg: SystemConfig,
    estimator: EstimatorPort,
    planner: PlannerPort,
    *,
    seed: int,
    episode_id: str | None = None,
    progress: Progress | None = None,
    scene: Scene | None = None,
) -> EpisodeResult:
    """Run one closed-loop episode against the two ports; see the module docstring for the time line.

    ``scene`` reuses a prepared world and ground truth (it must match ``cfg.sim`` and ``cfg.camera``);
    without it one is built and closed here. ``progress(k, K)`` is called after every iteration.
    """
    from planner.planner import object_pose

    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SimConfigError(f"seed must be an integer >= 0, got {seed!r}")
    own_scene = scene is None
    sc = make_scene(cfg) if scene is None else scene
    try:
        return _run(cfg, estimator, planner, sc, seed, episode_id or f"ep-{seed}", progress, object_pose)
    finally:
        if own_scene:
            sc.close()


def _run(
    cfg: SystemConfig,
    estimator: EstimatorPort,
    planner: PlannerPort,
    scene: Scene,
    seed: int,
    episode_id: str,
    progress: Progress | None,
    object_pose: Callable[..., np.ndarray],
) -> EpisodeResult:
    ep, cam, world = cfg.episode, cfg.camera, scene.world
    dt, K = ep.dt_s, ep.iterations
    res = cfg.map.resolution
    gt = voxel_centers(scene.gt_points, res)  # same voxels as the raw cloud, far fewer points
    # Always two draws in this order, so switching one randomization on never moves the other.
    azimuth_u, phase_u = _rng(seed, _STREAM_SCENARIO).uniform(size=2)
    traj = make_trajectory(
        cfg.trajectory,
        _rng(seed, _STREAM_TRAJECTORY),
        episode_time_range(ep.bootstrap_measurements, K, dt),
        phase=float(phase_u) if cfg.trajectory.random_phase else 0.0,
    )
    meas = MeasurementSource(traj, cfg.measurement, _rng(seed, _STREAM_MEASUREMENT))
    depth_rng = _rng(seed, _STREAM_DEPTH)
    limits = cfg.limits
    revealed = RevealedVoxels(res)
    aligner = GroundTruthAligner(gt, res)
    registering = cfg.registration.mode == "on"
    estimated = EstimatedReconstruction(res, registering, cfg.sim.shape_voxel_m)
    shape = EpisodeShape(scene.gt_surface, cfg.sim.shape_taus_m, cfg.sim.shape_voxel_m)
    map_truth = MapTruth()
    records: list[dict[str, Any]] = []

    estimator.start_episode(episode_id)
    planner.start_episode(episode_id)

    # The full covariance is reported only when it is anisotropic, so default runs make exactly the
    # isotropic estimator calls (and give bit-identical results) they always did.
    report_cov = cfg.measurement.sigma_along_m > 0

    def report(m: Measurement) -> None:
        estimator.update(m.t_s, m.xy, m.sigma_m if m.sigma_m > 0 else None, cov=m.cov if report_cov else None)

    per_step = cfg.measurement.fixes_per_step

    def measure(t_s: float) -> tuple[Any, float]:
        t0 = time.perf_counter()
        for j in range(per_step - 1, 0, -1):  # a faster source: the fixes of the step before t_s
            extra = meas.measure(t_s - j * dt / per_step)
            if extra is not None:
                report(extra)
        m = meas.measure(t_s)
        if m is not None:
            report(m)
        belief = estimator.belief_at(t_s)
        return (m, belief), 1e3 * (time.perf_counter() - t0)

    for j in range(ep.bootstrap_measurements, 0, -1):
        m = meas.measure(-j * dt)
        if m is not None:
            report(m)

    x0, y0, _, _, yaw0 = traj.state(0.0)
    a = yaw0 + math.radians(ep.start_azimuth_deg + ep.start_azimuth_jitter_deg * (2.0 * azimuth_u - 1.0))
    d = cfg.start_distance_m
    robot = (x0 + d * math.cos(a), y0 + d * math.sin(a), float(wrap_angle(a + math.pi)))

    plan_info: dict[str, Any] = {}
    for k in range(K + 1):
        t_k = k * dt
        timing: dict[str, float] = {}
        if k > 0:
            request = PlanRequest(
                t_s=(k - 1) * dt,
                dt_s=dt,
                robot_pose=robot,
                limits=limits,
                rng_seed=plan_seed(seed, k),
                iteration=k,
            )
            t0 = time.perf_counter()
            result = planner.plan(request)
            timing["plan"] = 1e3 * (time.perf_counter() - t0)
            prev = robot
            bx, by, byaw = (float(v) for v in result.best.base_pose)
            robot = (bx, by, byaw)
            plan_info = {
                "chosen_pose": list(robot),
                "chosen_index": int(result.best_index),
                "expected_score": _finite_or_none(result.expected_score),
                "degraded": bool(result.degraded),
                "degraded_reason": result.degraded_reason or None,
                "policy": str(getattr(result.policy, "value", result.policy)),
                "n_samples": int(result.n_samples),
                "n_feasible": int(sum(bool(c.feasible) for c in result.candidates)),
                "reachable": within_reach(prev, robot, limits[0], limits[1], dt),
                "planner_timing_ms": {str(n): float(v) for n, v in dict(result.timing_ms).items()},
            }
        world.set_robot_pose(*robot)
        x, y, vx, vy, yaw = (float(v) for v in traj.state(t_k))
        world.set_object_pose(x, y, yaw)
        (m, belief), timing["estimate"] = measure(t_k)

        t0 = time.perf_counter()
        T_world_cam = world.T_world_cam()
        depth = world.render_depth(
            T_world_cam,
            noise_sigma_m=cfg.sim.depth_noise_sigma_m,
            rng=depth_rng if cfg.sim.depth_noise_sigma_m > 0 else None,
        )
        timing["render"] = 1e3 * (time.perf_counter() - t0)

        t0 = time.perf_counter()
        frame = DepthFrame(t_s=t_k, depth_m=depth, K=cam.K, T_world_cam=T_world_cam, seq=k)
        outcome = planner.integrate(frame)
        timing["fuse"] = 1e3 * (time.perf_counter() - t0)
        extra: dict[str, Any] = {}
        if outcome is not None and outcome.registration is not None:
            timing["register"] = outcome.registration.time_ms
            extra = outcome.to_record()

        t0 = time.perf_counter()
        points_cam = backproject_depth(depth, cam)
        T_obj_true = planar_T(x, y, yaw)
        reg_truth = map_truth.score(outcome, T_obj_true)
        # The frame the planner fuses this depth in (PlanningSession.fusion_pose).
        threshold = cfg.planner.min_speed_mps
        fusion_belief = belief.with_min_speed(threshold)
        points_true = transform_points(invert_T(T_obj_true) @ T_world_cam, points_cam)
        revealed.add(points_true, k)
        comp = revealed.completeness(gt)
        T_obj_est = estimated.add_frame(
            k,
            T_world_cam,
            points_cam,
            fusion_belief,
            outcome,
            object_pose,
            partial(_belief_after, estimator, fusion_belief.t, threshold),
        )
        comp_est = estimated.completeness(gt)
        comp_ali = estimated.aligned(aligner)
        timing["metric"] = 1e3 * (time.perf_counter() - t0)
        t0 = time.perf_counter()
        shape.add_true(points_true)
        shape_rec = shape.score(estimated)
        timing["shape"] = 1e3 * (time.perf_counter() - t0)
        est_pose = [float(T_obj_est[0, 3]), float(T_obj_est[1, 3]), yaw_of(T_obj_est)]
        cam_dist, cam_angle = camera_geometry(T_world_cam, (x, y))

        records.append(
            {
                "iteration": k,
                "t_s": t_k,
                "completeness": comp,
                "completeness_estimated": comp_est,
                "completeness_aligned": comp_ali,
                "shape": shape_rec,
                "robot_pose": list(robot),
                "object_state": [x, y, vx, vy, yaw],
                "measurement": None if m is None else [m.t_s, float(m.xy[0]), float(m.xy[1])],
                "belief_mean": [float(v) for v in belief.mean],
                "belief_cov": [[float(v) for v in row] for row in belief.cov],
                **({"consistency": belief.consistency} if belief.consistency else {}),
                "estimated_object_pose": est_pose,
                "pose_error": {
                    "position_m": math.hypot(est_pose[0] - x, est_pose[1] - y),
                    "heading_deg": abs(math.degrees(float(wrap_angle(est_pose[2] - yaw)))),
                },
                **extra,
                **({"registration_truth": reg_truth} if reg_truth is not None else {}),
                "n_depth_points": len(points_cam),
                "camera_object_distance_m": cam_dist,
                "camera_object_angle_deg": _finite_or_none(cam_angle),
                **(plan_info if k > 0 else {}),
                "timing_ms": timing,
            }
        )
        log.debug("episode %s k=%d comp=%.1f est=%.1f", episode_id, k, comp, comp_est)
        if progress is not None:
            progress(k, K)

    return EpisodeResult(
        seed=seed,
        episode_id=episode_id,
        iterations=records,
        revealed_centers=revealed.centers().astype(np.float32),
        revealed_iteration=revealed.iterations(),
        shape_taus_m=tuple(cfg.sim.shape_taus_m),
    )
