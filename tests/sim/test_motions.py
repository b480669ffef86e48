"""The box families (bounce, stop_and_go, forward_backward, curved_bounce): inside the box, the speed
each claims, continuity, the heading rule at stops and reversals, seeded; over random seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapping.geometry import wrap_angle as wrap
from sim.errors import SimConfigError
from sim.motions import MIN_SPEED_MPS, MOTION_KINDS, FoldedMotion, Segment, SpeedProfile
from sim.trajectories import TrajectoryConfig, make_trajectory

SEEDS = st.integers(0, 2**32 - 1)
H = 1e-3  # s, the finite-difference step


def motion(kind: str, seed: int, **kw: object) -> FoldedMotion:
    traj = make_trajectory(TrajectoryConfig(kind=kind, **kw), np.random.default_rng(seed))  # type: ignore[arg-type]
    assert isinstance(traj, FoldedMotion)
    return traj


def states(traj: FoldedMotion, ts: np.ndarray) -> np.ndarray:
    return np.array([traj.state(float(t)) for t in ts])


@pytest.mark.parametrize("kind", MOTION_KINDS)
@settings(max_examples=8, deadline=None)
@given(seed=SEEDS, box=st.floats(1.0, 4.0))
def test_every_family_stays_inside_its_box_and_is_continuous(kind: str, seed: int, box: float) -> None:
    traj = motion(kind, seed, box_half_m=box)
    s = states(traj, np.arange(-20.0, 80.0, 0.1))
    assert np.all(np.abs(s[:, :2]) <= box + 1e-9)
    # Continuity: never farther between two samples than the top speed allows.
    assert np.all(np.hypot(*np.diff(s[:, :2], axis=0).T) <= 0.5 * 0.1 + 1e-9)
    # The point at t = 0 lies in the inner half of the box.
    assert np.all(np.abs(traj.state(0.0)[:2]) <= 0.5 * box + 1e-12)


@pytest.mark.parametrize("kind", MOTION_KINDS)
@settings(max_examples=15, deadline=None)
@given(seed=SEEDS, t=st.floats(-10.0, 60.0), speed=st.floats(0.1, 1.0))
def test_every_family_moves_at_the_speed_it_claims(kind: str, seed: int, t: float, speed: float) -> None:
    traj = motion(kind, seed, speed_mps=speed)
    claimed = traj.claimed_speed_mps(t)
    vx, vy = traj.state(t)[2:4]
    assert math.hypot(vx, vy) == pytest.approx(claimed, abs=1e-12)
    if kind in ("bounce", "curved_bounce"):
        assert claimed == pytest.approx(speed, rel=1e-12)
    a, b = traj.state(t - H), traj.state(t + H)
    if np.all(np.sign(a[2:4]) == np.sign(b[2:4])):  # no wall in between: the chord is the arc
        chord = math.hypot(b[0] - a[0], b[1] - a[1]) / (2 * H)
        assert chord == pytest.approx(claimed, abs=speed * 2e-5 + 1e-9)


@settings(max_examples=6, deadline=None)
@given(seed=SEEDS)
def test_stop_and_go_cruises_stops_and_keeps_its_heading_when_stopped(seed: int) -> None:
    cfg = TrajectoryConfig(kind="stop_and_go")
    traj = motion("stop_and_go", seed)
    period = cfg.go_s + cfg.stop_s
    ts = np.arange(0.0, period, 0.01)
    speed = np.array([traj.claimed_speed_mps(float(t)) for t in ts])
    assert speed.max() == pytest.approx(cfg.speed_mps)
    # Standing still for stop_s, cruising at full speed for go_s - 2 ramp_s, per cycle.
    assert np.mean(speed == 0.0) == pytest.approx(cfg.stop_s / period, abs=0.01)
    assert np.mean(np.isclose(speed, cfg.speed_mps)) == pytest.approx(
        (cfg.go_s - 2 * cfg.ramp_s) / period, abs=0.01
    )
    # Distance per cycle: speed x (go_s - ramp_s) along the path.
    s = states(traj, np.arange(0.0, period + 1e-9, 2e-3))
    steps = np.hypot(*np.diff(s[:, :2], axis=0).T)
    assert float(steps.sum()) == pytest.approx(cfg.speed_mps * (cfg.go_s - cfg.ramp_s), rel=2e-3)
    # The heading: that of the velocity when moving; unchanged while slow (no wall on the way).
    moving = np.hypot(s[:, 2], s[:, 3]) >= MIN_SPEED_MPS
    np.testing.assert_allclose(wrap(s[moving, 4] - np.arctan2(s[moving, 3], s[moving, 2])), 0.0, atol=1e-12)
    slow = np.flatnonzero(~moving)
    runs = np.split(slow, np.flatnonzero(np.diff(slow) > 1) + 1)
    for run in runs:
        if run.size and run[0] > 0:
            held = np.allclose(wrap(s[run, 4] - s[run[0] - 1, 4]), 0.0, atol=1e-9)
            assert held or np.any(np.abs(s[run, :2]) > 1.99)  # (or a wall met while slowing down)


@settings(max_examples=6, deadline=None)
@given(seed=SEEDS)
def test_forward_backward_returns_and_turns_round_or_backs_up(seed: int) -> None:
    cfg = TrajectoryConfig(kind="forward_backward", box_half_m=10.0)  # no wall: the pure reversal
    turning = motion("forward_backward", seed, box_half_m=10.0)
    backing = motion("forward_backward", seed, box_half_m=10.0, heading="path")
    period = 2 * cfg.go_s
    for t in (-3.3, 0.0, 1.7, 5.2):
        np.testing.assert_allclose(turning.state(t + period)[:2], turning.state(t)[:2], atol=1e-9)
    ts = np.arange(0.0, period, 0.01)
    a, b = states(turning, ts), states(backing, ts)
    np.testing.assert_allclose(a[:, :4], b[:, :4], atol=1e-12)
    # "path": one heading all along (the line's forward direction), velocity along +x or -x of it.
    np.testing.assert_allclose(wrap(b[:, 4] - b[0, 4]), 0.0, atol=1e-12)
    # "velocity": two headings 180 deg apart, the flip when the speed passes MIN_SPEED_MPS.
    rel = np.abs(wrap(a[:, 4] - b[:, 4]))
    assert set(np.round(rel, 9)) == {0.0, round(math.pi, 9)}
    flips = np.flatnonzero(np.diff(np.round(rel, 9)) != 0.0)
    assert len(flips) == 2
    for i in flips:  # the last sample before the flip is slow, the first after it fast again
        assert np.hypot(*a[i, 2:4]) < MIN_SPEED_MPS <= np.hypot(*a[i + 1, 2:4])


@settings(max_examples=15, deadline=None)
@given(seed=SEEDS)
def test_curved_bounce_turns_at_its_radius_between_walls(seed: int) -> None:
    cfg = TrajectoryConfig(kind="curved_bounce")
    traj = motion("curved_bounce", seed)
    s = states(traj, np.arange(0.0, 20.0, 0.01))
    rate = np.diff(np.unwrap(s[:, 4])) / 0.01
    smooth = np.abs(rate) < 5.0  # away from the reflections (a jump of the heading)
    assert smooth.mean() > 0.9
    np.testing.assert_allclose(np.abs(rate[smooth]), cfg.speed_mps / cfg.turn_radius_m, rtol=1e-6)


@pytest.mark.parametrize("kind", MOTION_KINDS)
def test_families_are_seeded(kind: str) -> None:
    ts = np.arange(-3.0, 11.0)
    a, b, c = (states(motion(kind, s), ts) for s in (5, 5, 6))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_a_bounce_reflects_specularly() -> None:
    traj = motion("bounce", 3, box_half_m=1.0)
    s = states(traj, np.arange(0.0, 30.0, 0.01))
    v = s[:, 2:4]
    hits = np.flatnonzero(np.any(np.sign(v[1:]) != np.sign(v[:-1]), axis=1))
    assert hits.size > 3
    for i in hits:
        before, after = v[i], v[i + 1]
        flipped = np.sign(before) != np.sign(after)
        np.testing.assert_allclose(np.abs(after), np.abs(before), atol=1e-12)  # same speed, mirrored
        assert flipped.sum() == 1 or np.all(np.abs(s[i, :2]) > 0.99)  # one wall (two only in a corner)
        wall_axis = int(np.argmax(flipped))
        assert abs(s[i, wall_axis]) > 1.0 - 0.5 * 0.01 - 1e-9


def test_speed_profile_pieces_integrate_and_find_the_last_fast_time() -> None:
    seg = Segment(2.0, 1.0, -1.0)
    x = np.linspace(0.0, 2.0, 20001)
    num = np.trapezoid([seg.factor(float(v)) for v in x], x)
    assert seg.integral(2.0) == pytest.approx(num, abs=1e-8)
    assert seg.integral(2.0) == pytest.approx(0.0, abs=1e-12)
    prof = SpeedProfile([Segment(1.0, 1.0, 1.0), Segment(1.0, 1.0, 0.0), Segment(1.0, 0.0, 0.0)])
    t = prof.last_at_least(2.5, 0.1)
    assert 1.0 < t < 2.0 and prof.factor(t) == pytest.approx(0.1)
    assert prof.last_at_least(0.5, 0.1) == 0.5
    assert prof.last_at_least(-0.2, 0.1) == pytest.approx(prof.last_at_least(2.8, 0.1) - 3.0)


def test_bad_box_family_config_is_one_line() -> None:
    for kw, key in (
        ({"go_s": 1.0, "ramp_s": 0.5}, "go_s"),
        ({"heading": "sideways"}, "heading"),
        ({"box_half_m": 0.0}, "box_half_m"),
        ({"kind": "bounce", "speed_mps": 0.01}, "speed_mps"),
        ({"csv_path": "a.csv"}, "csv_path"),
        ({"kind": "csv"}, "csv_path"),
    ):
        with pytest.raises(SimConfigError, match=key) as err:
            TrajectoryConfig(**kw)  # type: ignore[arg-type]
        assert "\n" not in str(err.value)
    with pytest.raises(SimConfigError, match="Generator"):
        make_trajectory(TrajectoryConfig(kind="bounce"))


def test_every_motion_family_is_a_trajectory_kind() -> None:
    from sim.trajectories import TRAJECTORY_KINDS

    assert set(MOTION_KINDS) <= set(TRAJECTORY_KINDS) and TRAJECTORY_KINDS[-1] == "csv"
