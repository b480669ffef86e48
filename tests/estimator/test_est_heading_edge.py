"""Edge of the low-speed heading rule: a zero velocity never defines a heading, even with threshold 0."""

import numpy as np

from estimator import Belief


def test_zero_velocity_keeps_previous_heading_even_with_zero_threshold() -> None:
    b = Belief(t=0.0, mean=np.zeros(4), cov=np.eye(4), prev_heading_rad=1.25, min_speed_mps=0.0)
    assert b.heading_rad == 1.25


def test_tiny_but_nonzero_velocity_defines_heading_with_zero_threshold() -> None:
    b = Belief(t=0.0, mean=[0.0, 0.0, 0.0, 1e-9], cov=np.eye(4), prev_heading_rad=1.25, min_speed_mps=0.0)
    assert np.isclose(b.heading_rad, np.pi / 2)


def test_with_min_speed_overrides_the_low_speed_threshold_and_none_keeps_it() -> None:
    slow = Belief(t=0.0, mean=np.array([0.0, 0.0, 0.0, 0.1]), cov=np.eye(4), prev_heading_rad=1.0)
    assert slow.with_min_speed(None) is slow
    assert slow.heading_rad == np.pi / 2  # 0.1 m/s is above the default 0.05 m/s
    stricter = slow.with_min_speed(0.2)
    assert stricter.min_speed_mps == 0.2 and stricter.heading_rad == 1.0  # below it: previous heading kept
    np.testing.assert_array_equal(stricter.mean, slow.mean)
