"""Visibility-aware frontier: the height band in closed form, conservative against brute-force
projection from sampled candidate cameras, and its effect on a plan."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from planner_helpers import CAM, moving_beliefs, shell_sets

from mapping.geometry import invert_T, planar_T, transform_points
from planner import Planner, PlannerConfig, VoxelSets
from planner.visibility import height_band, vertical_fov, visible_frontier_mask

RES = 0.03


def test_band_of_the_level_camera_in_closed_form() -> None:
    pitch, up, down = vertical_fov(CAM)
    assert pitch == 0.0
    assert up == math.atan(119.5 / 277.19) and down == math.atan(120.5 / 277.19)
    bottom, top = height_band(CAM, 1.0, 2.0)
    assert float(top) == 0.3 + 2.0 * (119.5 / 277.19)  # farthest candidate sees highest
    assert float(bottom) == 0.3 - 2.0 * (120.5 / 277.19)
    # voxel above the centre: kept just under the band's top, dropped just over it
    r_max = 1.9
    top_c = 0.3 + (r_max + RES * math.sqrt(2) / 2) * math.tan(up)
    z = np.array([top_c + RES / 2 - 1e-6, top_c + RES / 2 + 1e-6])
    keep = visible_frontier_mask(np.stack([np.zeros(2), np.zeros(2), z], 1), CAM, 1.7, r_max, RES)
    assert keep.tolist() == [True, False]


def _seen_by_some_camera(P: np.ndarray, r_min: float, r_max: float, rng: np.random.Generator) -> np.ndarray:
    """Brute force: voxel centres (object frame) inside the image and depth range of any of many
    cameras on radii [r_min, r_max] looking at the centre."""
    seen = np.zeros(len(P), dtype=bool)
    for az in np.linspace(-math.pi, math.pi, 72, endpoint=False):
        for r in np.linspace(r_min, r_max, 4):
            T_obj_cam = planar_T(r * math.cos(az), r * math.sin(az), az + math.pi) @ CAM.T_base_cam
            Q = transform_points(invert_T(T_obj_cam), P)
            z = Q[:, 2]
            u = CAM.fx * Q[:, 0] / np.where(z > 0, z, 1) + CAM.cx
            v = CAM.fy * Q[:, 1] / np.where(z > 0, z, 1) + CAM.cy
            inside = (z > CAM.min_depth_m) & (z < CAM.max_depth_m)
            inside &= (u >= -0.5) & (u <= CAM.width - 0.5) & (v >= -0.5) & (v <= CAM.height - 0.5)
            seen |= inside
    return seen


def test_mask_never_drops_a_voxel_some_candidate_sees() -> None:
    rng = np.random.default_rng(3)
    P = np.stack(
        [rng.uniform(-0.8, 0.8, 4000), rng.uniform(-0.8, 0.8, 4000), rng.uniform(0.02, 1.3, 4000)], 1
    )
    for r_min, r_max in ((1.7, 1.7), (1.2, 1.5), (1.7, 1.9)):
        keep = visible_frontier_mask(P, CAM, r_min, r_max, RES)
        seen = _seen_by_some_camera(P, r_min, r_max, rng)
        assert not np.any(seen & ~keep)
        assert 0 < np.sum(~keep) < len(P)  # it does drop something (the voxels high above the centre)
        assert np.all(P[~keep, 2] > 0.9)


def test_planner_scores_only_the_visible_frontier() -> None:
    base = shell_sets()
    high = np.stack(np.meshgrid(np.arange(-0.1, 0.1, RES), np.arange(-0.1, 0.1, RES), [1.28]), -1).reshape(
        -1, 3
    )
    sets = VoxelSets(np.vstack([base.frontier, high]), base.occupied, RES)
    current, predicted = moving_beliefs()
    args = (current, predicted, (2.2, 0.3, np.pi), (1.5, 1.2), 1.0)
    on = Planner(PlannerConfig(visible_frontier_only=True)).plan_sets(sets, *args, rng_seed=4)
    ref = Planner(PlannerConfig()).plan_sets(base, *args, rng_seed=4)  # the high voxels never existed
    off = Planner(PlannerConfig()).plan_sets(sets, *args, rng_seed=4)
    s_on, s_ref, s_off = (np.array([c.score for c in r.candidates]) for r in (on, ref, off))
    np.testing.assert_array_equal(s_on, s_ref)
    assert not np.array_equal(s_off, s_ref, equal_nan=True)
    assert dataclasses.replace(PlannerConfig(), visible_frontier_only=True).visible_frontier_only
