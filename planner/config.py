"""Typed planner configuration (defaults follow the paper) and the policy names (``planner.policies``).

``PlannerConfig`` is a frozen dataclass with every default in code; a TOML ``[planner]`` table
overrides only what differs (``mua_config.from_mapping``). Validation runs once, in ``__post_init__``,
and a bad value raises ``ConfigError`` naming the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal

from mapping.camera import Camera
from planner.errors import ConfigError
from planner.sensor_range import RangeRule


class Policy(StrEnum):
    """Viewpoint-selection methods compared in the paper; all share candidates, reachability and map."""

    MC = "mc"  # expected score over N samples of the predictive belief (the method)
    MEAN = "mean"  # score once at the predictive mean
    NONPREDICTIVE = "nonpredictive"  # the mc pipeline applied to the current belief (no propagation)
    TRACKING = "tracking"  # feasible candidate closest to the predicted position, no scoring
    RANDOM = "random"  # uniform over feasible candidates

    @classmethod
    def parse(cls, value: Policy | str) -> Policy:
        """``Policy`` from a member or its value; ``ConfigError`` for an unknown name."""
        if isinstance(value, Policy):
            return value
        try:
            return cls(str(value))
        except ValueError:
            raise ConfigError(
                f"unknown policy {value!r} (known: {', '.join(p.value for p in cls)})"
            ) from None


@dataclass(frozen=True)
class PlannerConfig:
    """All planner parameters. Units: metres, radians, pixels (camera).

    Clustering: GMM k is chosen by BIC within ``[k_min_*, k_max_*]`` (capped by the number of points);
    BIC differences below ``bic_tie_tol`` count as ties and go to the smaller k. ``reg_covar_m2`` of
    None means the quantization variance voxel²/12 of the map resolution (a smaller floor lets
    components collapse onto single voxel planes, and BIC then swings between seeds). Sets larger
    than ``max_cluster_points`` are sub-sampled deterministically (seeded by ``seed``).
    ``min_speed_mps`` of None keeps each belief's own low-speed heading threshold.
    ``visible_frontier_only`` scores only the frontier voxels some candidate's frustum can contain.
    ``range_rule`` keeps the views within the depth camera's range (``planner.sensor_range``; "paper"
    is the published rule without a range term).
    """

    policy: Policy = Policy.MC
    n_samples: int = 40
    candidate_shape: Literal["ellipse", "ring"] = "ellipse"
    range_rule: RangeRule = RangeRule.CAP
    n_candidates: int = 72
    r_off_m: float = 1.7
    kappa: float = 2.0
    alpha: float = 0.5
    k_min_frontier: int = 1
    k_max_frontier: int = 20
    k_min_occupied: int = 1
    k_max_occupied: int = 20
    camera: Camera = field(default_factory=Camera)
    min_speed_mps: float | None = None
    seed: int = 0
    exact_clipping: bool = True
    warm_start: bool = True
    bic_tie_tol: float = 20.0
    reg_covar_m2: float | None = None
    em_max_iter: int = 100
    em_tol: float = 1e-3
    mvee_tol: float = 1e-2
    max_cluster_points: int = 1500
    #: drop frontier voxels outside every candidate's view-frustum height band (planner.visibility)
    visible_frontier_only: bool = False
    #: Registration-aware selection: keep only candidates whose expected overlap with the known surface
    #: (weighted occupied / total projected area) is at least this; 0 = the plain PB-NBV choice.
    min_overlap: float = 0.0
    #: What the planner does while the belief's consistency monitor reports "high" (the motion model no
    #: longer explains the data): "none" (plan as usual) or "tracking" (follow the predicted position).
    on_inconsistent: str = "none"

    def __post_init__(self) -> None:
        if self.on_inconsistent not in ("none", "tracking"):
            raise ConfigError(f"on_inconsistent: expected none|tracking, got {self.on_inconsistent!r}")
        try:
            object.__setattr__(self, "policy", Policy.parse(self.policy))
        except ConfigError as exc:
            raise ConfigError(f"policy: {exc}") from None
        try:
            object.__setattr__(self, "range_rule", RangeRule.parse(self.range_rule))
        except ConfigError as exc:
            raise ConfigError(f"range_rule: {exc}") from None
        ints = {
            "n_samples": (self.n_samples, 1),
            "n_candidates": (self.n_candidates, 1),
            "k_min_frontier": (self.k_min_frontier, 1),
            "k_min_occupied": (self.k_min_occupied, 1),
            "em_max_iter": (self.em_max_iter, 1),
            "max_cluster_points": (self.max_cluster_points, 16),
            "seed": (self.seed, 0),
        }
        for name, (value, lowest) in ints.items():
            if isinstance(value, bool) or not isinstance(value, int) or value < lowest:
                raise ConfigError(f"{name}: expected an integer >= {lowest}, got {value!r}")
        if self.k_max_frontier < self.k_min_frontier:
            raise ConfigError(f"k_max_frontier: must be >= k_min_frontier={self.k_min_frontier}")
        if self.k_max_occupied < self.k_min_occupied:
            raise ConfigError(f"k_max_occupied: must be >= k_min_occupied={self.k_min_occupied}")
        if self.candidate_shape not in ("ellipse", "ring"):
            raise ConfigError(f"candidate_shape: expected 'ellipse' or 'ring', got {self.candidate_shape!r}")
        positive = {"r_off_m": self.r_off_m, "em_tol": self.em_tol, "mvee_tol": self.mvee_tol}
        for name, number in positive.items():
            if not (isinstance(number, int | float) and math.isfinite(number) and number > 0):
                raise ConfigError(f"{name}: expected a finite number > 0, got {number!r}")
        if not (math.isfinite(self.kappa) and self.kappa >= 0):
            raise ConfigError(f"kappa: expected a finite number >= 0, got {self.kappa!r}")
        if not (0 < self.alpha <= 1):
            raise ConfigError(f"alpha: expected 0 < alpha <= 1 (paper Eq. depth order), got {self.alpha!r}")
        if not (isinstance(self.min_overlap, int | float) and 0.0 <= self.min_overlap < 1.0):
            raise ConfigError(f"min_overlap: expected 0 <= min_overlap < 1, got {self.min_overlap!r}")
        if not (math.isfinite(self.bic_tie_tol) and self.bic_tie_tol >= 0):
            raise ConfigError(f"bic_tie_tol: expected a finite number >= 0, got {self.bic_tie_tol!r}")
        for name, opt in (("reg_covar_m2", self.reg_covar_m2), ("min_speed_mps", self.min_speed_mps)):
            if opt is not None and not (math.isfinite(opt) and opt > 0):
                raise ConfigError(f"{name}: expected None or a finite number > 0, got {opt!r}")
        if not isinstance(self.camera, Camera):
            raise ConfigError(f"camera: expected a mapping.Camera, got {type(self.camera).__name__}")
