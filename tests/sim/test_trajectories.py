"""Trajectories: constant step length, yaw tangent to the path, seeded reproducibility; measurements."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.errors import SimConfigError
from sim.measurements import MeasurementConfig, MeasurementSource
from sim.trajectories import TrajectoryConfig, make_trajectory

GEOMETRIC = ["circle", "figure8", "line", "wiggle", "s_curve"]


@pytest.mark.parametrize("kind", GEOMETRIC)
@settings(max_examples=10, deadline=None)
@given(step=st.floats(0.2, 1.0), t0=st.floats(-3.0, 8.0))
def test_geometric_paths_move_one_step_per_dt_tangent_to_the_path(kind: str, step: float, t0: float) -> None:
    traj = make_trajectory(TrajectoryConfig(kind=kind, speed_mps=step))  # type: ignore[arg-type]
    # Arc length over one step = step_m: integrate the speed-scaled chord over fine sub-steps.
    ts = np.linspace(t0, t0 + 1.0, 201)
    xy = np.array([traj.state(t)[:2] for t in ts])
    arc = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    assert arc == pytest.approx(step, rel=2e-3)
    x, y, vx, vy, yaw = traj.state(t0)
    assert math.hypot(vx, vy) == pytest.approx(step, rel=1e-9)
    assert yaw == pytest.approx(math.atan2(vy, vx), abs=1e-12)
    # Heading is tangent: the finite-difference direction matches yaw.
    d = np.array(traj.state(t0 + 1e-4)[:2]) - np.array([x, y])
    assert math.atan2(d[1], d[0]) == pytest.approx(yaw, abs=1e-3)


def test_every_geometric_path_starts_at_the_origin() -> None:
    for kind in GEOMETRIC:
        np.testing.assert_allclose(
            make_trajectory(TrajectoryConfig(kind=kind)).state(0.0)[:2],  # type: ignore[arg-type]
            [0, 0],
            atol=1e-6,
        )


def test_cv_random_is_seeded_and_without_noise_is_a_straight_line() -> None:
    cfg = TrajectoryConfig(kind="cv_random", q_c=0.01)
    a = make_trajectory(cfg, np.random.default_rng(5))
    b = make_trajectory(cfg, np.random.default_rng(5))
    c = make_trajectory(cfg, np.random.default_rng(6))
    ts = np.arange(-3.0, 11.0)
    sa = np.array([a.state(t) for t in ts])
    np.testing.assert_array_equal(sa, np.array([b.state(t) for t in ts]))
    assert not np.allclose(sa, np.array([c.state(t) for t in ts]))
    np.testing.assert_allclose(sa[3, :2], [0.0, 0.0], atol=1e-12)
    steps = np.hypot(*np.diff(sa[:, :2], axis=0).T)
    assert 0.3 < float(np.mean(steps)) < 0.7
    still = make_trajectory(TrajectoryConfig(kind="cv_random", q_c=0.0), np.random.default_rng(1))
    s = np.array([still.state(t) for t in ts])
    np.testing.assert_allclose(np.hypot(*np.diff(s[:, :2], axis=0).T), 0.5, rtol=1e-9)
    np.testing.assert_allclose(s[:, 4], s[0, 4], atol=1e-12)


def test_cv_random_stays_near_its_arena() -> None:
    traj = make_trajectory(
        TrajectoryConfig(kind="cv_random", q_c=0.015, arena_radius_m=3.0),
        np.random.default_rng(11),
        (-5.0, 200.0),
    )
    r = [math.hypot(*traj.state(t)[:2]) for t in np.arange(0.0, 200.0, 1.0)]
    assert max(r) < 6.0


def test_bad_trajectory_config_raises() -> None:
    with pytest.raises(SimConfigError, match="speed_mps"):
        TrajectoryConfig(speed_mps=0.0)
    with pytest.raises(SimConfigError, match="kind"):
        TrajectoryConfig(kind="spiral")  # type: ignore[arg-type]
    with pytest.raises(SimConfigError, match="Generator"):
        make_trajectory(TrajectoryConfig(kind="cv_random"))


def test_measurements_are_seeded_noisy_dropped_and_delayed() -> None:
    traj = make_trajectory(TrajectoryConfig(kind="line"))
    src = MeasurementSource(traj, MeasurementConfig(sigma_m=0.1), np.random.default_rng(0))
    errs = np.array([src.measure(float(t)).xy - traj.state(float(t))[:2] for t in range(2000)])  # type: ignore[union-attr]
    assert float(np.std(errs)) == pytest.approx(0.1, rel=0.05)
    assert np.all(np.abs(errs.mean(axis=0)) < 0.01)
    delayed = MeasurementSource(traj, MeasurementConfig(sigma_m=0.0, delay_s=0.5), np.random.default_rng(0))
    m = delayed.measure(3.0)
    assert m is not None and m.t_s == 2.5
    np.testing.assert_allclose(m.xy, traj.state(2.5)[:2])
    lossy = MeasurementSource(traj, MeasurementConfig(dropout_prob=0.3), np.random.default_rng(2))
    kept = sum(lossy.measure(float(t)) is not None for t in range(2000))
    assert 0.65 * 2000 < kept < 0.75 * 2000
    with pytest.raises(SimConfigError, match="dropout_prob"):
        MeasurementConfig(dropout_prob=1.0)
