"""Several robots, one moving object: the closed-loop episode of a team (``docs/multi-robot.md``).

The time line, the random streams and the metrics are ``sim.episode``'s (its helpers, not a copy):
one trajectory, one measurement stream and one estimator for the target, and R robots that start
spread evenly around it (robot i at the start azimuth + i * 360 / R degrees, or
``TeamConfig.start_spread_deg`` apart). At each step every robot still there plans
(``TeamPort.plan``: coordinated requests name the whole team, so the planner answers them from one
joint plan; independent robots plan alone on the shared map), moves to its chosen view, and its depth
frame (rendered in robot order) is fused into the target's one map. The completeness and shape curves
measure the union of every robot's returns. With one robot the episode is
``sim.episode.run_episode``'s, bit for bit (tested).

``TeamConfig.leave`` makes robots disappear: robot i is gone from iteration k on (no plan, no frame);
its teammates still name it, so their joint plans are degraded with the reason.

Records: the per-iteration keys of ``run_episode`` (the first robot's pose, camera geometry and plan;
``n_depth_points`` summed over the robots), plus ``robots``: every robot's pose and plan.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import partial
from typing import Any, Protocol

import numpy as np

from mapping.geometry import invert_T, planar_T, transform_points, wrap_angle, yaw_of
from planner.reachability import within_reach
from sim.alignment import GroundTruthAligner
from sim.episode import (
    _STREAM_DEPTH,
    _STREAM_MEASUREMENT,
    _STREAM_SCENARIO,
    _STREAM_TRAJECTORY,
    EpisodeResult,
    Scene,
    _belief_after,
    _finite_or_none,
    _rng,
    make_scene,
    plan_seed,
)
from sim.errors import SimConfigError
from sim.estimated_frame import EstimatedReconstruction
from sim.frame_stats import camera_geometry
from sim.ground_truth import backproject_depth
from sim.measurements import MeasurementSource
from sim.metrics import RevealedVoxels, voxel_centers
from sim.ports import DepthFrame, EstimatorPort, PlanRequest
from sim.settings import SystemConfig
from sim.shape_episode import EpisodeShape
from sim.trajectories import episode_time_range, make_trajectory


@dataclass(frozen=True)
class TeamConfig:
    """``robots`` on the target; ``coordinated``: joint plans (else each robot plans alone on the
    shared map); ``leave``: ``(robot index, iteration)`` pairs, the robot gone from that iteration on;
    ``start_spread_deg``: azimuth between neighbouring robots at the start (None: 360 / robots)."""

    robots: int = 2
    coordinated: bool = True
    leave: tuple[tuple[int, int], ...] = ()
    start_spread_deg: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.robots, bool) or not isinstance(self.robots, int) or not 1 <= self.robots <= 16:
            raise SimConfigError(f"team.robots: expected an integer in 1..16, got {self.robots!r}")
        for pair in self.leave:
            if len(pair) != 2 or not 0 <= pair[0] < self.robots or pair[1] < 1:
                raise SimConfigError(
                    f"team.leave: expected (robot 0..{self.robots - 1}, iteration >= 1), got {pair}"
                )


def team_from_table(table: Any, where: str = "team") -> TeamConfig:
    """A ``TeamConfig`` from a config table (``leave`` as a list of pairs); an unknown key is a one-line
    error naming it."""
    if not isinstance(table, dict):
        raise SimConfigError(f"{where}: expected a table, got {table!r}")
    known = ("robots", "coordinated", "leave", "start_spread_deg")
    for key in table:
        if key not in known:
            raise SimConfigError(f"{where}.{key}: unknown key (known: {', '.join(known)})")
    leave = tuple(tuple(int(v) for v in pair) for pair in table.get("leave", ()))
    return TeamConfig(
        robots=table.get("robots", 2),
        coordinated=bool(table.get("coordinated", True)),
        leave=tuple((p[0], p[1]) if len(p) == 2 else (-1, 0) for p in leave),
        start_spread_deg=None if table.get("start_spread_deg") is None else float(table["start_spread_deg"]),
    )


class TeamPort(Protocol):
    """The planner side of a team: one map for the target, a plan per robot per step."""

    def start_episode(self, episode_id: str, robot_ids: tuple[str, ...]) -> None: ...
    def integrate(self, robot_id: str, frame: DepthFrame) -> Any: ...
    def plan(self, requests: dict[str, PlanRequest]) -> dict[str, Any]: ...


def robot_ids(episode_id: str, n: int) -> tuple[str, ...]:
    """The robots' ids of an episode (one key chunk each)."""
    return tuple(f"{episode_id}-r{i}" for i in range(n))


def run_team_episode(
    cfg: SystemConfig,
    team_cfg: TeamConfig,
    estimator: EstimatorPort,
    team: TeamPort,
    *,
    seed: int,
    episode_id: str | None = None,
    scene: Scene | None = None,
) -> EpisodeResult:
    """One closed-loop episode of ``team_cfg.robots`` robots (module docstring); ``scene`` as for
    ``run_episode``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SimConfigError(f"seed must be an integer >= 0, got {seed!r}")
    own = scene is None
    sc = make_scene(cfg) if scene is None else scene
    try:
        return _TeamRun(cfg, team_cfg, estimator, team, sc, seed, episode_id or f"ep-{seed}").run()
    finally:
        if own:
            sc.close()


class _TeamRun:
    """One team episode's state, stepped by ``run``."""

    def __init__(
        self,
        cfg: SystemConfig,
        team_cfg: TeamConfig,
        estimator: EstimatorPort,
        team: TeamPort,
        scene: Scene,
        seed: int,
        episode_id: str,
    ) -> None:
        ep = cfg.episode
        self.cfg, self.team_cfg, self.estimator, self.team = cfg, team_cfg, estimator, team
        self.scene, self.seed, self.episode_id = scene, seed, episode_id
        self.ids = robot_ids(episode_id, team_cfg.robots)
        self.gt = voxel_centers(scene.gt_points, cfg.map.resolution)
        self.azimuth_u, phase_u = _rng(seed, _STREAM_SCENARIO).uniform(size=2)
        self.traj = make_trajectory(
            cfg.trajectory,
            _rng(seed, _STREAM_TRAJECTORY),
            episode_time_range(ep.bootstrap_measurements, ep.iterations, ep.dt_s),
            phase=float(phase_u) if cfg.trajectory.random_phase else 0.0,
        )
        self.meas = MeasurementSource(self.traj, cfg.measurement, _rng(seed, _STREAM_MEASUREMENT))
        self.depth_rng = _rng(seed, _STREAM_DEPTH)
        res = cfg.map.resolution
        self.revealed = RevealedVoxels(res)
        self.aligner = GroundTruthAligner(self.gt, res)
        self.estimated = EstimatedReconstruction(res, False, cfg.sim.shape_voxel_m)
        self.shape = EpisodeShape(scene.gt_surface, cfg.sim.shape_taus_m, cfg.sim.shape_voxel_m)
        self.gone = {self.ids[i]: k for i, k in team_cfg.leave}

    def run(self) -> EpisodeResult:
        if self.cfg.registration.mode == "on":
            raise SimConfigError("a team episode fuses at the belief's pose: registration must be off")
        ep = self.cfg.episode
        self.estimator.start_episode(self.episode_id)
        self.team.start_episode(self.episode_id, self.ids)
        for j in range(ep.bootstrap_measurements, 0, -1):
            self._report(self.meas.measure(-j * ep.dt_s))
        poses = self._start_poses()
        records = []
        for k in range(ep.iterations + 1):
            here = [r for r in self.ids if self.gone.get(r, ep.iterations + 1) > k]
            timing: dict[str, float] = {}
            plans: dict[str, dict[str, Any]] = {}
            if k > 0:
                t0 = time.perf_counter()
                plans = self._plan(k, {r: poses[r] for r in here})
                timing["plan"] = 1e3 * (time.perf_counter() - t0)
                poses.update({r: tuple(plans[r]["chosen_pose"]) for r in here})
            records.append(self._observe(k, here, poses, plans, timing))
        return EpisodeResult(
            seed=self.seed,
            episode_id=self.episode_id,
            iterations=records,
            revealed_centers=self.revealed.centers().astype(np.float32),
            revealed_iteration=self.revealed.iterations(),
            labels={"robots": self.team_cfg.robots, "coordinated": self.team_cfg.coordinated},
            shape_taus_m=tuple(self.cfg.sim.shape_taus_m),
        )

    def _report(self, m: Any) -> None:
        if m is None:
            return
        report_cov = self.cfg.measurement.sigma_along_m > 0  # as run_episode: isotropic calls by default
        self.estimator.update(
            m.t_s, m.xy, m.sigma_m if m.sigma_m > 0 else None, cov=m.cov if report_cov else None
        )

    def _start_poses(self) -> dict[str, tuple[float, float, float]]:
        ep = self.cfg.episode
        x0, y0, _, _, yaw0 = self.traj.state(0.0)
        a0 = yaw0 + math.radians(
            ep.start_azimuth_deg + ep.start_azimuth_jitter_deg * (2.0 * self.azimuth_u - 1.0)
        )
        d, n, spread = self.cfg.start_distance_m, len(self.ids), self.team_cfg.start_spread_deg
        step = 2.0 * math.pi / n if spread is None else math.radians(spread)
        poses = {}
        for i, r in enumerate(self.ids):
            a = a0 + step * i
            poses[r] = (x0 + d * math.cos(a), y0 + d * math.sin(a), float(wrap_angle(a + math.pi)))
        return poses

    def _plan(self, k: int, poses: dict[str, tuple[float, float, float]]) -> dict[str, dict[str, Any]]:
        """Every present robot's plan of step k, as plan records."""
        dt, limits = self.cfg.episode.dt_s, self.cfg.limits
        team = self.ids if self.team_cfg.coordinated and len(self.ids) > 1 else ()
        target = self.episode_id if len(self.ids) > 1 else None
        seed = plan_seed(self.seed, k)
        requests = {
            r: PlanRequest((k - 1) * dt, dt, pose, limits, seed, iteration=k, team=team, target_id=target)
            for r, pose in poses.items()
        }
        results = self.team.plan(requests)
        out = {}
        for r, result in results.items():
            bx, by, byaw = (float(v) for v in result.best.base_pose)
            chosen = (bx, by, byaw)
            out[r] = {
                "chosen_pose": list(chosen),
                "chosen_index": int(result.best_index),
                "expected_score": _finite_or_none(result.expected_score),
                "degraded": bool(result.degraded),
                "degraded_reason": result.degraded_reason or None,
                "policy": str(getattr(result.policy, "value", result.policy)),
                "n_samples": int(result.n_samples),
                "n_feasible": int(sum(bool(c.feasible) for c in result.candidates)),
                "reachable": within_reach(poses[r], chosen, limits[0], limits[1], dt),
                "planner_timing_ms": {str(n): float(v) for n, v in dict(result.timing_ms).items()},
            }
        return out

    def _observe(
        self,
        k: int,
        here: list[str],
        poses: dict[str, tuple[float, float, float]],
        plans: dict[str, dict[str, Any]],
        timing: dict[str, float],
    ) -> dict[str, Any]:
        """Object to t_k, its measurement, every present robot's frame fused; the iteration's record."""
        from planner.planner import object_pose

        cfg, world, t_k = self.cfg, self.scene.world, k * self.cfg.episode.dt_s
        x, y, vx, vy, yaw = (float(v) for v in self.traj.state(t_k))
        world.set_object_pose(x, y, yaw)
        t0 = time.perf_counter()
        for j in range(cfg.measurement.fixes_per_step - 1, 0, -1):
            self._report(self.meas.measure(t_k - j * cfg.episode.dt_s / cfg.measurement.fixes_per_step))
        m = self.meas.measure(t_k)
        self._report(m)
        belief = self.estimator.belief_at(t_k)
        timing["estimate"] = 1e3 * (time.perf_counter() - t0)
        T_obj_true = planar_T(x, y, yaw)
        fusion_belief = belief.with_min_speed(cfg.planner.min_speed_mps)
        views, n_points = {}, 0
        for r in here:
            world.set_robot_pose(*poses[r])
            T_world_cam = world.T_world_cam()
            noise = cfg.sim.depth_noise_sigma_m
            depth = world.render_depth(
                T_world_cam, noise_sigma_m=noise, rng=self.depth_rng if noise > 0 else None
            )
            outcome = self.team.integrate(
                r, DepthFrame(t_s=t_k, depth_m=depth, K=cfg.camera.K, T_world_cam=T_world_cam, seq=k)
            )
            points_cam = backproject_depth(depth, cfg.camera)
            n_points += len(points_cam)
            points_true = transform_points(invert_T(T_obj_true) @ T_world_cam, points_cam)
            self.revealed.add(points_true, k)
            self.shape.add_true(points_true)
            after = partial(_belief_after, self.estimator, fusion_belief.t, cfg.planner.min_speed_mps)
            T_obj_est = self.estimated.add_frame(
                k, T_world_cam, points_cam, fusion_belief, outcome, object_pose, after
            )
            views[r] = T_world_cam
        first = here[0] if here else self.ids[0]
        comp, comp_est = self.revealed.completeness(self.gt), self.estimated.completeness(self.gt)
        comp_ali = self.estimated.aligned(self.aligner)
        cam_dist, cam_angle = camera_geometry(views.get(first, np.eye(4)), (x, y))
        est_pose = (
            [float(T_obj_est[0, 3]), float(T_obj_est[1, 3]), yaw_of(T_obj_est)] if here else [x, y, yaw]
        )
        return {
            "iteration": k,
            "t_s": t_k,
            "completeness": comp,
            "completeness_estimated": comp_est,
            "completeness_aligned": comp_ali,
            "shape": self.shape.score(self.estimated),
            "robot_pose": list(poses[first]),
            "object_state": [x, y, vx, vy, yaw],
            "measurement": None if m is None else [m.t_s, float(m.xy[0]), float(m.xy[1])],
            "belief_mean": [float(v) for v in belief.mean],
            "belief_cov": [[float(v) for v in row] for row in belief.cov],
            "estimated_object_pose": est_pose,
            "pose_error": {
                "position_m": math.hypot(est_pose[0] - x, est_pose[1] - y),
                "heading_deg": abs(math.degrees(float(wrap_angle(est_pose[2] - yaw)))),
            },
            "n_depth_points": n_points,
            "camera_object_distance_m": cam_dist,
            "camera_object_angle_deg": _finite_or_none(cam_angle),
            **(plans.get(first, {}) if k > 0 else {}),
            "robots": [
                {"robot_id": r, "robot_pose": list(poses[r]), "present": r in here, **plans.get(r, {})}
                for r in self.ids
            ],
            "timing_ms": timing,
        }
