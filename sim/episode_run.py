"""The run record of an episode (``EpisodeRun``: its streams, scorers, robot pose and records), the
record of one iteration (``Observation``), and the episode's random streams.

Apart from ``sim.episode`` (the loop's steps) so that a variant of the loop builds on the same record.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from estimator.belief import Belief
from mapping.registration_types import RegistrationMode
from sim.alignment import GroundTruthAligner
from sim.estimated_frame import EstimatedReconstruction
from sim.measurements import Measurement, MeasurementSource
from sim.metrics import RevealedVoxels, voxel_centers
from sim.registration_truth import MapTruth
from sim.scene import Scene
from sim.settings import SystemConfig
from sim.shape_episode import EpisodeShape
from sim.trajectories import Trajectory, episode_time_range, make_trajectory

# stream 3 is the plan seeds' (planner.request.plan_seed: the ROS 2 node derives them the same way)
_STREAM_TRAJECTORY, _STREAM_MEASUREMENT, _STREAM_DEPTH, _STREAM_SCENARIO = 0, 1, 2, 4

Pose2 = tuple[float, float, float]


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, stream]))


def finite_or_none(x: Any) -> float | None:
    """``x`` as a float, or None when it is not a finite number (a record is JSON: no inf, no nan)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


@contextmanager
def timed(timing_ms: dict[str, float], name: str) -> Iterator[None]:
    """Store the wall time of the block in ``timing_ms[name]`` (ms)."""
    t0 = time.perf_counter()
    yield
    timing_ms[name] = 1e3 * (time.perf_counter() - t0)


@dataclass
class EpisodeRun:
    """The run record: what one episode keeps between its steps, built once per run (``prepare``)
    from the config and the seed's random streams, and updated by the steps of ``Episode``."""

    cfg: SystemConfig
    seed: int
    episode_id: str
    registration: RegistrationMode
    trajectory: Trajectory
    measurements: MeasurementSource
    depth_rng: np.random.Generator
    azimuth_u: float  # the scenario's uniform draw for the start azimuth jitter
    gt_voxels: np.ndarray  # (M, 3) ground-truth voxel centres, true object frame
    revealed: RevealedVoxels
    aligner: GroundTruthAligner
    estimated: EstimatedReconstruction
    shape: EpisodeShape
    map_truth: MapTruth = field(default_factory=MapTruth)
    robot: Pose2 = (0.0, 0.0, 0.0)  # base pose (x_m, y_m, yaw_rad) the robot is at
    plan_info: dict[str, Any] = field(default_factory=dict)  # the last plan's record fields
    records: list[dict[str, Any]] = field(default_factory=list)

    @classmethod
    def prepare(cls, cfg: SystemConfig, scene: Scene, seed: int, episode_id: str) -> EpisodeRun:
        """Streams and scorers of the episode of ``seed`` in ``scene``."""
        ep, res = cfg.episode, cfg.map.resolution
        gt = voxel_centers(scene.gt_points, res)  # same voxels as the raw cloud, far fewer points
        # Always two draws in this order, so switching one randomization on never moves the other.
        azimuth_u, phase_u = _rng(seed, _STREAM_SCENARIO).uniform(size=2)
        trajectory = make_trajectory(
            cfg.trajectory,
            _rng(seed, _STREAM_TRAJECTORY),
            episode_time_range(ep.bootstrap_measurements, ep.iterations, ep.dt_s),
            phase=float(phase_u) if cfg.trajectory.random_phase else 0.0,
        )
        mode = RegistrationMode.of(cfg.registration)
        return cls(
            cfg=cfg,
            seed=seed,
            episode_id=episode_id,
            registration=mode,
            trajectory=trajectory,
            measurements=MeasurementSource(trajectory, cfg.measurement, _rng(seed, _STREAM_MEASUREMENT)),
            depth_rng=_rng(seed, _STREAM_DEPTH),
            azimuth_u=float(azimuth_u),
            gt_voxels=gt,
            revealed=RevealedVoxels(res),
            aligner=GroundTruthAligner(gt, res),
            estimated=EstimatedReconstruction(res, mode is RegistrationMode.ON, cfg.sim.shape_voxel_m),
            shape=EpisodeShape(scene.gt_surface, cfg.sim.shape_taus_m, cfg.sim.shape_voxel_m),
        )


@dataclass
class Observation:
    """What iteration ``k`` saw: the true object state, the fix and belief at ``t_s``, the depth image
    from ``T_world_cam`` (4, 4) and the planner's fusion outcome (None: a remote one not in time)."""

    k: int
    t_s: float
    object_state: tuple[float, float, float, float, float]  # x_m, y_m, vx_mps, vy_mps, yaw_rad
    measurement: Measurement | None
    belief: Belief
    T_world_cam: np.ndarray
    depth_m: np.ndarray
    outcome: Any
    timing_ms: dict[str, float]
    # filled by the scoring steps
    n_depth_points: int = 0
    registration_truth: dict[str, Any] | None = None
    completeness: float = 0.0
    completeness_estimated: float = 0.0
    completeness_aligned: float = 0.0
    T_world_obj_est: np.ndarray = field(default_factory=lambda: np.eye(4))
    shape: dict[str, Any] = field(default_factory=dict)
