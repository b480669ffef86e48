"""Typed settings of the simulator and the episode, and the whole-system config assembled from the cores'.

``SystemConfig`` nests one frozen dataclass per part; TOML tables of the same names override only what
differs (``load_system_config``)::

    [sim]          target, size, depth noise, ground truth, cache     (SimConfig)
    [episode]      iterations, Δt, bootstrap, robot limits, start     (EpisodeConfig)
    [trajectory]   path kind and shape                                 (sim.trajectories.TrajectoryConfig)
    [measurement]  position noise (+ along-track), dropouts, delay     (sim.measurements.MeasurementConfig)
    [camera]       intrinsics, range, mount                            (mapping.Camera)
    [estimator]    smoother backend, q_c, meas_sigma, window ...       (estimator.SmootherConfig)
    [map]          voxel grid                                          (mapping.MapConfig)
    [planner]      policy, samples, candidates, score ...              (planner.PlannerConfig)
    [registration] scan-to-map registration before fusion (mode off|on) (mapping.RegistrationConfig)

The camera is one: ``[camera]`` is the simulator's and the planner's (``planner.camera`` follows it).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from estimator import SmootherConfig
from mapping.camera import Camera
from mapping.registration import RegistrationConfig
from mapping.voxel_map import MapConfig
from mua_config import ConfigFileError, from_mapping, load_toml, replace_from_mapping, to_dict
from planner.config import PlannerConfig
from sim.errors import SimConfigError
from sim.measurements import MeasurementConfig
from sim.trajectories import TrajectoryConfig

#: version of results.json: bump it whenever a field is added, removed or changes meaning (a test holds
#: the field list of every version: tests/sim/results_schema.json)
#: 3: runs gain completeness_aligned, position/heading error, registration records.
#: 4: registration max_inlier_rmse_m, max_hypotheses; estimator lateral_sigma_mps; measurement
#:    fixes_per_step; runs gain registration_outcomes (registrations scored against the truth).
#: 5: trajectory box_half_m, turn_radius_m, go_s, stop_s, ramp_s, heading, csv_path (the box
#:    families and recorded tracks).
#:    Runs gain frame statistics (depth_points, frames_with_data, frames, camera_object_distance_m,
#:    camera_object_angle_deg, degraded_angle_deg, path_length_m; per iteration the distance and angle);
#:    planner range_rule.
#: 6: shape metrics: sim gt_surface_spacing_m, shape_voxel_m, shape_taus_m; iterations gain ``shape``
#:    (precision / recall / F per τ, accuracy, completion, Chamfer in the true, estimated and aligned
#:    frames) and timing_ms.shape; runs gain shape_taus_m, fscore* curves, final / mean fscore*,
#:    final_fscore_by_tau*, final_chamfer_m*; summary and paired rows gain the F-score columns.
#: 7: registration depth_sigma_m (the poor_fit bound derived from the sensor's noise), retry_refused
#:    (refused frames kept and registered late; iterations may gain late_registrations); estimator
#:    consistency_window, consistency_alpha, planner on_inconsistent (iterations may gain consistency).
SCHEMA_VERSION = 7
#: the first schema whose runs carry the shape metrics (readers name what older reports lack)
SHAPE_SCHEMA_VERSION = 6


@dataclass(frozen=True)
class SimConfig:
    """The simulated world. ``target``: pybullet_data name (bunny, duck, teddy, random_urdfs/NNN) or a
    .obj/.urdf path; ``up_axis`` overrides how a user mesh is stored ("y" or "z"). The ground truth is
    cached under ``cache_dir`` ("" disables the cache). The shape metrics score the depth returns kept
    one per ``shape_voxel_m`` cell against points sampled on the mesh every ``gt_surface_spacing_m``
    (mean spacing), at the thresholds ``shape_taus_m`` (metres; 0.02, the headline, must be one)."""

    target: str = "bunny"
    object_size_m: float = 0.9
    up_axis: str | None = None
    depth_noise_sigma_m: float = 0.0
    gt_views: int = 24
    gt_r_off_m: float = 1.7
    cache_dir: str = "~/.cache/mua-nbv"
    gt_surface_spacing_m: float = 0.004
    shape_voxel_m: float = 0.005
    shape_taus_m: tuple[float, ...] = (0.01, 0.02, 0.03, 0.05)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.object_size_m) and self.object_size_m > 0):
            raise SimConfigError(f"sim.object_size_m: must be > 0, got {self.object_size_m!r}")
        if not (math.isfinite(self.depth_noise_sigma_m) and self.depth_noise_sigma_m >= 0):
            raise SimConfigError(f"sim.depth_noise_sigma_m: must be >= 0, got {self.depth_noise_sigma_m!r}")
        if self.gt_views < 1 or not (self.gt_r_off_m > 0):
            raise SimConfigError("sim.gt_views must be >= 1 and sim.gt_r_off_m > 0")
        for name in ("gt_surface_spacing_m", "shape_voxel_m"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise SimConfigError(f"sim.{name}: must be > 0, got {value!r}")
        taus = self.shape_taus_m
        if not taus or not all(isinstance(t, int | float) and math.isfinite(t) and t > 0 for t in taus):
            raise SimConfigError(f"sim.shape_taus_m: must be positive lengths, got {taus!r}")
        if not any(abs(t - 0.02) < 1e-9 for t in taus):
            raise SimConfigError(f"sim.shape_taus_m: must contain 0.02 (the headline F-score), got {taus!r}")
        if self.up_axis not in (None, "y", "z"):
            raise SimConfigError(f"sim.up_axis: expected 'y' or 'z', got {self.up_axis!r}")


@dataclass(frozen=True)
class EpisodeConfig:
    """One closed-loop episode (paper Sec. Experiments).

    Robot limits follow the paper's speed factor: the reach per planning step is
    ``v_max·Δt = reach_factor × (object displacement per step = trajectory.speed_mps·Δt)``; the default
    2.0 gives 1 m per step against the object's 0.5 m. ``omega_max·Δt = omega_max_deg_per_step`` (90°).
    The robot starts at ``start_distance_m`` (None: the planner's r_off) from the object's start, at
    ``start_azimuth_deg`` from the object's heading (90° = on its left), facing it; with
    ``start_azimuth_jitter_deg`` > 0 each seed shifts that azimuth uniformly within ± the jitter.
    """

    iterations: int = 10
    dt_s: float = 1.0
    bootstrap_measurements: int = 3
    reach_factor: float = 2.0
    omega_max_deg_per_step: float = 90.0
    start_distance_m: float | None = None
    start_azimuth_deg: float = 90.0
    #: each episode adds a seeded uniform offset in [-jitter, +jitter] degrees to ``start_azimuth_deg``
    start_azimuth_jitter_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise SimConfigError(f"episode.iterations: must be >= 1, got {self.iterations!r}")
        if self.bootstrap_measurements < 0:
            raise SimConfigError(
                f"episode.bootstrap_measurements: must be >= 0, got {self.bootstrap_measurements}"
            )
        for name in ("dt_s", "reach_factor", "omega_max_deg_per_step"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SimConfigError(f"episode.{name}: must be > 0, got {value!r}")
        jitter = self.start_azimuth_jitter_deg
        if not (math.isfinite(jitter) and 0 <= jitter <= 180):
            raise SimConfigError(f"episode.start_azimuth_jitter_deg: must be in [0, 180], got {jitter!r}")
        if self.start_distance_m is not None and not self.start_distance_m > 0:
            raise SimConfigError(f"episode.start_distance_m: must be > 0, got {self.start_distance_m!r}")


@dataclass(frozen=True)
class SystemConfig:
    """Everything one episode needs; see the module docstring for the TOML tables."""

    sim: SimConfig = field(default_factory=SimConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    measurement: MeasurementConfig = field(default_factory=MeasurementConfig)
    camera: Camera = field(default_factory=Camera)
    estimator: SmootherConfig = field(default_factory=SmootherConfig)
    map: MapConfig = field(default_factory=MapConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)

    def __post_init__(self) -> None:
        # One camera: a planner table without its own camera follows [camera]; two different ones is an error.
        if self.planner.camera != self.camera:
            if self.planner.camera != Camera():
                raise SimConfigError("planner.camera differs from camera: set the camera once, in [camera]")
            object.__setattr__(self, "planner", dataclasses.replace(self.planner, camera=self.camera))

    @property
    def limits(self) -> tuple[float, float]:
        """Robot limits (v_max_mps, omega_max_radps) from the speed factor (see ``EpisodeConfig``)."""
        ep = self.episode
        return ep.reach_factor * self.trajectory.speed_mps, math.radians(ep.omega_max_deg_per_step) / ep.dt_s

    @property
    def start_distance_m(self) -> float:
        return self.episode.start_distance_m or self.planner.r_off_m


def _as_config_error(exc: Exception) -> ConfigFileError:
    return exc if isinstance(exc, ConfigFileError) else ConfigFileError(str(exc))


def system_config_from_mapping(data: Mapping[str, Any], base: SystemConfig | None = None) -> SystemConfig:
    """``base`` (default: defaults) with the tables of ``data`` overridden; one-line errors name the key."""
    try:
        if base is None:
            return from_mapping(SystemConfig, data)
        return replace_from_mapping(base, data)
    except ConfigFileError:
        raise
    except (ValueError, TypeError) as exc:  # a core's own validation error (estimator/mapping/planner/sim)
        raise _as_config_error(exc) from None


def load_system_config(path: str | Path | None, base: SystemConfig | None = None) -> SystemConfig:
    """The config of a TOML file (None: defaults) over ``base``."""
    if path is None:
        return base or SystemConfig()
    return system_config_from_mapping(load_toml(path), base)


def system_config_to_dict(cfg: SystemConfig) -> dict[str, Any]:
    """Plain nested data (JSON/TOML friendly) of a config; ``planner.camera`` is left out (= ``camera``)."""
    data: dict[str, Any] = to_dict(cfg)
    data["planner"].pop("camera", None)
    return data


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value) if not isinstance(value, float) or math.isfinite(value) else '"nan"'
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise SimConfigError(f"cannot write {value!r} to TOML")


def to_toml(data: Mapping[str, Any], prefix: str = "") -> str:
    """A small TOML writer for nested tables of scalars and lists (None values are omitted: they are
    the defaults 'unset' in every config here)."""
    lines: list[str] = []
    scalars = {k: v for k, v in data.items() if not isinstance(v, Mapping) and v is not None}
    tables = {k: v for k, v in data.items() if isinstance(v, Mapping)}
    if prefix and scalars:
        lines.append(f"[{prefix}]")
    lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
    for k, v in tables.items():
        if lines:
            lines.append("")
        lines.append(to_toml(v, f"{prefix}.{k}" if prefix else k).rstrip("\n"))
    return "\n".join(lines) + "\n"
