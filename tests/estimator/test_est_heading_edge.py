"""Edge of the low-speed heading rule: a zero velocity never defines a heading, even with threshold 0."""

import numpy as np

from estimator import Belief


def test_zero_velocity_keeps_previous_heading_even_with_zero_threshold() -> None:
    b = Belief(t=0.0, mean=np.zeros(4), cov=np.eye(4), prev_heading_rad=1.25, min_speed_mps=0.0)
    assert b.heading_rad == 1.25


def test_tiny_but_nonzero_velocity_defines_heading_with_zero_threshold() -> None:
    b = Belief(t=0.0, mean=[0.0, 0.0, 0.0, 1e-9], cov=np.eye(4), prev_heading_rad=1.25, min_speed_mps=0.0)
    assert np.isclose(b.heading_rad, np.pi / 2)
