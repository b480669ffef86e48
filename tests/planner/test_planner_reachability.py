"""One reach check: ``within_reach`` is ``feasible_mask`` of one pose, the slack is ``BOUNDARY_SLACK``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapping.geometry import planar_T, wrap_angle, yaw_of
from planner.reachability import BOUNDARY_SLACK, feasible_mask, travel, travel_cost, within_reach

ROBOT = (1.0, -2.0, 3.0)  # near +pi: a turn across the wrap is the short one
V, W, DT = 0.5, 0.4, 2.0  # 1 m, 0.8 rad


def test_within_reach_is_the_mask_of_one_pose() -> None:
    rng = np.random.default_rng(3)
    xy = np.array(ROBOT[:2]) + rng.uniform(-1.5, 1.5, (400, 2))
    yaw = rng.uniform(-math.pi, math.pi, 400)
    mask = feasible_mask(xy, yaw, ROBOT, V, W, DT)
    assert 0 < mask.sum() < len(mask)
    single = [
        within_reach(ROBOT, (float(x), float(y), float(a)), V, W, DT)
        for (x, y), a in zip(xy, yaw, strict=True)
    ]
    assert single == mask.tolist()
    dist, turn = travel(xy, yaw, ROBOT)
    assert np.array_equal(travel_cost(xy, yaw, ROBOT), dist + 1e-6 * turn)


@pytest.mark.parametrize(
    ("pose", "inside"),
    [
        ((ROBOT[0] + V * DT, ROBOT[1], ROBOT[2]), True),  # exactly on the distance limit
        ((ROBOT[0] + V * DT + 10 * BOUNDARY_SLACK, ROBOT[1], ROBOT[2]), False),
        ((ROBOT[0], ROBOT[1], float(wrap_angle(ROBOT[2] + W * DT - 1e-12))), True),  # across +-pi
        ((ROBOT[0], ROBOT[1], float(wrap_angle(ROBOT[2] - W * DT - 1e-6))), False),
        ((math.nan, 0.0, 0.0), False),
    ],
)
def test_the_limits_hold_with_the_slack(pose: tuple[float, float, float], inside: bool) -> None:
    assert within_reach(ROBOT, pose, V, W, DT) is inside


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, math.pi, -math.pi + 1e-9])
def test_yaw_of_a_planar_transform(yaw: float) -> None:
    T = planar_T(0.3, -0.2, yaw)
    assert yaw_of(T) == math.atan2(T[1, 0], T[0, 0]) and yaw_of(T[:3, :3]) == yaw_of(T)
    assert abs(float(wrap_angle(yaw_of(T) - yaw))) < 1e-12
