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

The loop is ``Episode.run`` and ``Episode.iteration``: one commented step per line of the time line,
each step a method over the run record (``EpisodeRun``), so a variant of the loop reuses the steps.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from mapping.geometry import invert_T, planar_T, transform_points, wrap_angle, yaw_of
from planner.planner import PlanResult, object_pose
from planner.reachability import within_reach
from planner.request import plan_seed
from sim.episode_result import EpisodeResult
from sim.episode_run import (
    _STREAM_TRAJECTORY,
    EpisodeRun,
    Observation,
    Pose2,
    _rng,
    finite_or_none,
    timed,
)
from sim.errors import SimConfigError
from sim.frame_stats import camera_geometry
from sim.ground_truth import backproject_depth
from sim.measurements import Measurement
from sim.ports import DepthFrame, EstimatorPort, PlannerPort, PlanRequest
from sim.scene import Scene, make_scene
from sim.settings import SystemConfig

# _rng and _STREAM_TRAJECTORY stay importable here: tests rebuild an episode's trajectory with them.
__all__ = [
    "_STREAM_TRAJECTORY",
    "Episode",
    "EpisodeResult",
    "EpisodeRun",
    "Observation",
    "Scene",
    "_rng",
    "make_scene",
    "plan_seed",
    "run_episode",
]

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


class Episode:
    """One closed-loop episode against the two ports; see the module docstring for the time line."""

    def __init__(
        self, cfg: SystemConfig, estimator: EstimatorPort, planner: PlannerPort, scene: Scene, run: EpisodeRun
    ) -> None:
        self.cfg, self.estimator, self.planner, self.scene, self.state = cfg, estimator, planner, scene, run
        # The full covariance is reported only when it is anisotropic, so default runs make exactly
        # the isotropic estimator calls (and give bit-identical results) they always did.
        self._report_cov = cfg.measurement.sigma_along_m > 0

    def run(self, progress: Progress | None = None) -> EpisodeResult:
        """Bootstrap, then iterations k = 0..K; ``progress(k, K)`` after each."""
        run, K = self.state, self.cfg.episode.iterations
        # 1. Fresh state on both services: a new smoother, an empty map.
        self.estimator.start_episode(run.episode_id)
        self.planner.start_episode(run.episode_id)
        # 2. Bootstrap: the fixes before t_0 give the smoother a velocity estimate.
        self.bootstrap()
        # 3. The robot starts start_distance_m from the object at t_0, facing it.
        run.robot = self.start_pose()
        for k in range(K + 1):
            run.records.append(self.iteration(k))
            rec = run.records[-1]
            log.debug(
                "episode %s k=%d comp=%.1f est=%.1f",
                run.episode_id,
                k,
                rec["completeness"],
                rec["completeness_estimated"],
            )
            if progress is not None:
                progress(k, K)
        # 14. The result: the records and the revealed voxels (true object frame).
        return EpisodeResult(
            seed=run.seed,
            episode_id=run.episode_id,
            iterations=run.records,
            revealed_centers=run.revealed.centers().astype(np.float32),
            revealed_iteration=run.revealed.iterations(),
            shape_taus_m=tuple(self.cfg.sim.shape_taus_m),
        )

    def iteration(self, k: int) -> dict[str, Any]:
        """Iteration ``k`` (k = 0: the initial view, no plan); returns its record."""
        run, t_k = self.state, k * self.cfg.episode.dt_s
        timing: dict[str, float] = {}
        # 4. Plan at t_{k-1} for t_k and drive there (teleport: the chosen view is reachable).
        if k > 0:
            with timed(timing, "plan"):
                result = self.planner.plan(self.plan_request(k))
            run.plan_info = self.execute(result)
        # 5. The world at t_k: the robot at its pose, the object at its true state.
        state = self.place_world(t_k)
        # 6. The estimator gets this step's fixes and answers the belief at t_k.
        with timed(timing, "estimate"):
            m = self.measure(t_k)
            belief = self.estimator.belief_at(t_k)
        # 7. Render the depth image from the robot's camera.
        with timed(timing, "render"):
            T_world_cam, depth = self.render()
        # 8. The planner fuses it (registered to its map first with registration on).
        with timed(timing, "fuse"):
            outcome = self.planner.integrate(
                DepthFrame(t_s=t_k, depth_m=depth, K=self.cfg.camera.K, T_world_cam=T_world_cam, seq=k)
            )
        if outcome is not None and outcome.registration is not None:
            timing["register"] = outcome.registration.time_ms
        obs = Observation(k, t_k, state, m, belief, T_world_cam, depth, outcome, timing)
        with timed(timing, "metric"):
            points_cam = backproject_depth(depth, self.cfg.camera)
            # 9-10. The registration scored against the true object pose, the returns placed in the
            # true object frame, and their completeness.
            points_true = self.place_true(obs, points_cam)
            obs.completeness = run.revealed.completeness(run.gt_voxels)
            # 11. ... placed in the estimated object frame, and that reconstruction aligned.
            self.score_estimated(obs, points_cam)
        # 12. Shape metrics (F-score, Chamfer) in the three frames.
        with timed(timing, "shape"):
            run.shape.add_true(points_true)
            obs.shape = run.shape.score(run.estimated)
        # 13. The iteration's record.
        return self.record(obs)

    def place_true(self, obs: Observation, points_cam: np.ndarray) -> np.ndarray:
        """The frame's returns (N, 3) in the true object frame, added to the revealed voxels; the
        registration (registration on) scored against the true object pose."""
        run = self.state
        obs.n_depth_points = len(points_cam)
        T_world_obj_true = planar_T(obs.object_state[0], obs.object_state[1], obs.object_state[4])
        obs.registration_truth = run.map_truth.score(obs.outcome, T_world_obj_true)
        points_true = transform_points(invert_T(T_world_obj_true) @ obs.T_world_cam, points_cam)
        run.revealed.add(points_true, obs.k)
        return points_true

    def bootstrap(self) -> None:
        """Report the fixes at -B·Δt .. -Δt (B = ``episode.bootstrap_measurements``)."""
        ep = self.cfg.episode
        for j in range(ep.bootstrap_measurements, 0, -1):
            m = self.state.measurements.measure(-j * ep.dt_s)
            if m is not None:
                self.report(m)

    def start_pose(self) -> Pose2:
        """The start base pose: ``start_distance_m`` from the object at t_0, at the configured azimuth
        (plus its jitter) from the object's heading, facing the object."""
        ep, run = self.cfg.episode, self.state
        x0, y0, _, _, yaw0 = run.trajectory.state(0.0)
        jitter_deg = ep.start_azimuth_jitter_deg * (2.0 * run.azimuth_u - 1.0)
        a = yaw0 + math.radians(ep.start_azimuth_deg + jitter_deg)
        d = self.cfg.start_distance_m
        return (x0 + d * math.cos(a), y0 + d * math.sin(a), float(wrap_angle(a + math.pi)))

    def plan_request(self, k: int) -> PlanRequest:
        """The request of iteration ``k``: plan at t_{k-1} for execution Δt later."""
        dt = self.cfg.episode.dt_s
        return PlanRequest(
            t_s=(k - 1) * dt,
            dt_s=dt,
            robot_pose=self.state.robot,
            limits=self.cfg.limits,
            rng_seed=plan_seed(self.state.seed, k),
            iteration=k,
        )

    def execute(self, result: PlanResult) -> dict[str, Any]:
        """Move the robot to the plan's best view; returns the plan's record fields."""
        run, (v_max, omega_max) = self.state, self.cfg.limits
        prev = run.robot
        bx, by, byaw = (float(v) for v in result.best.base_pose)
        run.robot = (bx, by, byaw)
        return {
            "chosen_pose": list(run.robot),
            "chosen_index": int(result.best_index),
            "expected_score": finite_or_none(result.expected_score),
            "degraded": bool(result.degraded),
            "degraded_reason": result.degraded_reason or None,
            "policy": str(getattr(result.policy, "value", result.policy)),
            "n_samples": int(result.n_samples),
            "n_feasible": int(sum(bool(c.feasible) for c in result.candidates)),
            "reachable": within_reach(prev, run.robot, v_max, omega_max, self.cfg.episode.dt_s),
            "planner_timing_ms": {str(n): float(v) for n, v in dict(result.timing_ms).items()},
        }

    def place_world(self, t_s: float) -> tuple[float, float, float, float, float]:
        """Put the robot at its pose and the object at its true state at ``t_s``; returns that state
        (x_m, y_m, vx_mps, vy_mps, yaw_rad)."""
        world = self.scene.world
        world.set_robot_pose(*self.state.robot)
        x, y, vx, vy, yaw = (float(v) for v in self.state.trajectory.state(t_s))
        world.set_object_pose(x, y, yaw)
        return x, y, vx, vy, yaw

    def report(self, m: Measurement) -> None:
        """One fix to the estimator (its own sigma when it has one; the full covariance when
        anisotropic)."""
        cov = m.cov if self._report_cov else None
        self.estimator.update(m.t_s, m.xy, m.sigma_m if m.sigma_m > 0 else None, cov=cov)

    def measure(self, t_s: float) -> Measurement | None:
        """Report the fixes of the step ending at ``t_s`` (``fixes_per_step`` of them: a faster
        source's earlier ones first); returns the fix at ``t_s`` (None: dropped)."""
        per_step, dt = self.cfg.measurement.fixes_per_step, self.cfg.episode.dt_s
        for j in range(per_step - 1, 0, -1):
            extra = self.state.measurements.measure(t_s - j * dt / per_step)
            if extra is not None:
                self.report(extra)
        m = self.state.measurements.measure(t_s)
        if m is not None:
            self.report(m)
        return m

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """``T_world_cam`` (4, 4) of the robot's camera and its depth image (H, W) in metres."""
        world, sigma_m = self.scene.world, self.cfg.sim.depth_noise_sigma_m
        T_world_cam = world.T_world_cam()
        depth = world.render_depth(
            T_world_cam, noise_sigma_m=sigma_m, rng=self.state.depth_rng if sigma_m > 0 else None
        )
        return T_world_cam, depth

    def score_estimated(self, obs: Observation, points_cam: np.ndarray) -> None:
        """Add the frame's returns (N, 3, camera frame) to the estimated-frame reconstruction where
        the planner fused them (``PlanningSession.fusion_pose``) and score it, raw and aligned."""
        run, threshold = self.state, self.cfg.planner.min_speed_mps
        fusion_belief = obs.belief.with_min_speed(threshold)
        belief_after = partial(_belief_after, self.estimator, fusion_belief.t, threshold)
        obs.T_world_obj_est = run.estimated.add_frame(
            obs.k, obs.T_world_cam, points_cam, fusion_belief, obs.outcome, object_pose, belief_after
        )
        obs.completeness_estimated = run.estimated.completeness(run.gt_voxels)
        obs.completeness_aligned = run.estimated.aligned(run.aligner)

    def record(self, obs: Observation) -> dict[str, Any]:
        """The JSON-ready record of one iteration (key order kept: it is the results files' order)."""
        x, y, _, _, yaw = obs.object_state
        m, belief, T = obs.measurement, obs.belief, obs.T_world_obj_est
        est_pose = [float(T[0, 3]), float(T[1, 3]), yaw_of(T)]
        cam_dist, cam_angle = camera_geometry(obs.T_world_cam, (x, y))
        fused = obs.outcome is not None and obs.outcome.registration is not None
        return {
            "iteration": obs.k,
            "t_s": obs.t_s,
            "completeness": obs.completeness,
            "completeness_estimated": obs.completeness_estimated,
            "completeness_aligned": obs.completeness_aligned,
            "shape": obs.shape,
            "robot_pose": list(self.state.robot),
            "object_state": list(obs.object_state),
            "measurement": None if m is None else [m.t_s, float(m.xy[0]), float(m.xy[1])],
            "belief_mean": [float(v) for v in belief.mean],
            "belief_cov": [[float(v) for v in row] for row in belief.cov],
            **({"consistency": belief.consistency} if belief.consistency else {}),
            "estimated_object_pose": est_pose,
            "pose_error": {
                "position_m": math.hypot(est_pose[0] - x, est_pose[1] - y),
                "heading_deg": abs(math.degrees(float(wrap_angle(est_pose[2] - yaw)))),
            },
            **(obs.outcome.to_record() if fused else {}),
            **({"registration_truth": obs.registration_truth} if obs.registration_truth is not None else {}),
            "n_depth_points": obs.n_depth_points,
            "camera_object_distance_m": cam_dist,
            "camera_object_angle_deg": finite_or_none(cam_angle),
            **(self.state.plan_info if obs.k > 0 else {}),
            "timing_ms": obs.timing_ms,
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
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SimConfigError(f"seed must be an integer >= 0, got {seed!r}")
    own_scene = scene is None
    sc = make_scene(cfg) if scene is None else scene
    try:
        run = EpisodeRun.prepare(cfg, sc, seed, episode_id or f"ep-{seed}")
        return Episode(cfg, estimator, planner, sc, run).run(progress)
    finally:
        if own_scene:
            sc.close()
