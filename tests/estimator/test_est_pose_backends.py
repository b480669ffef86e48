"""Pose tracking in every backend: the 9-state GTSAM graphs equal the Kalman reference, out-of-order
arrival equals in-order arrival, both to 1e-9, on random sequences mixing position fixes and map-pose
measurements (hypothesis); measurements older than the window are refused as too old."""

from __future__ import annotations

import numpy as np
import pytest
from est_helpers import GTSAM_BACKENDS, config
from hypothesis import given, settings
from hypothesis import strategies as st
from pose_helpers import arrival_order, assert_full_match, feed, in_order, run_out_of_order, scenario

from estimator import TimeOrderError, TooOldError, make_smoother

ALL = (*GTSAM_BACKENDS, "kalman")

params = st.fixed_dictionaries({
    "q_c": st.floats(1e-3, 0.1), "meas_sigma": st.floats(0.05, 0.3), "window": st.integers(2, 7),
    "q_yaw": st.floats(1e-3, 0.5), "q_anchor": st.floats(1e-6, 1e-2), "q_anchor_yaw": st.floats(1e-7, 1e-3),
    "init_yaw_var": st.floats(0.1, 4.0), "init_yaw_rate_var": st.floats(0.01, 1.0),
    "anchor_sigma_xy_m": st.floats(0.01, 0.5), "anchor_sigma_yaw_rad": st.floats(0.01, 1.0),
    # the lateral-velocity factor off (None, 0) or on, from loose to tight
    "lateral_sigma_mps": st.one_of(st.none(), st.just(0.0), st.floats(0.005, 1.0)),
    # the anchor's translation a world-frame random walk, or turning with the predicted yaw rate
    "anchor_turns": st.booleans(),
})


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 16), p_pose=st.floats(0.2, 0.8),
       max_delay=st.floats(0.0, 4.0), kw=params)
def test_gtsam_equals_kalman_with_poses_and_out_of_order_arrival(
    backend: str, seed: int, n: int, p_pose: float, max_delay: float, kw: dict[str, float],
) -> None:
    rng = np.random.default_rng(seed)
    meas = scenario(rng, n, p_pose)
    order = arrival_order(rng, n, max_delay)
    sm, ref = make_smoother(config(backend, **kw)), make_smoother(config("kalman", **kw))
    acc_sm, bel_sm = run_out_of_order(sm, meas, order)
    acc_ref, bel_ref = run_out_of_order(ref, meas, order)
    assert acc_sm == acc_ref  # the same too_old decisions
    for a, b in zip(bel_sm, bel_ref, strict=True):
        assert_full_match(a, b)
    t = bel_ref[-1].t + 0.7
    assert_full_match(sm.predict(t), ref.predict(t))
    assert sm.n_updates == ref.n_updates == len(acc_ref)


@pytest.mark.parametrize("backend", ALL)
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 16), p_pose=st.floats(0.0, 0.8),
       max_delay=st.floats(0.5, 5.0), kw=params)
def test_out_of_order_arrival_equals_in_order_arrival(
    backend: str, seed: int, n: int, p_pose: float, max_delay: float, kw: dict[str, float],
) -> None:
    rng = np.random.default_rng(seed)
    meas = scenario(rng, n, p_pose)
    order = arrival_order(rng, n, max_delay)
    ooo = make_smoother(config(backend, **kw))
    accepted, beliefs = run_out_of_order(ooo, meas, order)
    ordered = make_smoother(config(backend, **kw))
    last = None
    for i in in_order(accepted, meas):
        last = feed(ordered, meas[i])
    assert last is not None
    assert_full_match(beliefs[-1], last)
    assert_full_match(ooo.predict(last.t + 1.3), ordered.predict(last.t + 1.3))
    # and the two keep agreeing on what comes next
    nxt = last.t + 0.5
    assert_full_match(ooo.update(nxt, last.mean[:2]), ordered.update(nxt, last.mean[:2]))


@pytest.mark.parametrize("backend", ALL)
def test_too_old_is_refused_with_its_reason_and_no_state_change(backend: str) -> None:
    sm = make_smoother(config(backend, window=3))
    for k in range(5):
        sm.update(float(k), [0.5 * k, 0.0])
    sm.update_pose(4.0, [2.0, 0.0, 0.1], np.diag([1e-3, 1e-3, 1e-2]))
    assert sm.window_start == 2.0
    before, n = sm.latest, sm.n_updates
    for call in (lambda: sm.update(1.5, [0.7, 0.0]),
                 lambda: sm.update_pose(1.99, [1.0, 0.0, 0.0], np.diag([1e-3, 1e-3, 1e-2]))):
        with pytest.raises(TooOldError) as exc:
            call()
        assert exc.value.reason == "too_old" and isinstance(exc.value, TimeOrderError)
        assert "\n" not in str(exc.value)
        assert sm.latest is before and sm.n_updates == n
    # the oldest kept state itself still takes measurements
    b = sm.update(2.0, [1.0, 0.01])
    assert b.t == 4.0 and sm.n_updates == n + 1


@pytest.mark.parametrize("backend", ALL)
def test_an_earlier_first_pose_moves_the_start_of_pose_tracking(backend: str) -> None:
    """A pose older than the current first pose (inside the window) re-starts pose tracking at its own
    time: the same as if it had arrived first."""
    cov = np.diag([1e-3, 1e-3, 1e-2])
    fixes = [(float(k), [0.5 * k, 0.1 * k]) for k in range(6)]
    a, b = make_smoother(config(backend, window=8)), make_smoother(config(backend, window=8))
    for t, xy in fixes:
        a.update(t, xy)
    a.update_pose(5.0, [2.5, 0.5, 0.25], cov)
    late = a.update_pose(2.5, [1.25, 0.25, 0.2], cov)
    for t, xy in fixes[:3]:
        b.update(t, xy)
    b.update_pose(2.5, [1.25, 0.25, 0.2], cov)
    for t, xy in fixes[3:]:
        b.update(t, xy)
    assert_full_match(late, b.update_pose(5.0, [2.5, 0.5, 0.25], cov))


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
def test_window_stays_bounded_with_poses_and_late_measurements(backend: str) -> None:
    """A long run with poses and a late fix every step keeps ``window`` states in the graph."""
    window = 4
    sm = make_smoother(config(backend, window=window))
    rng = np.random.default_rng(2)
    cov = np.diag([1e-3, 1e-3, 1e-2])
    for k in range(40):
        sm.update(float(k), np.array([0.5 * k, 0.0]) + rng.normal(0, 0.1, 2))
        if k >= 3:
            sm.update_pose(k - 0.5, [0.5 * k - 0.25, 0.0, 0.0], cov)  # late, between two states
    # 4 states of x, v, theta, omega, b after the last step
    assert sm.core.graph_size()["values"] == 5 * window  # type: ignore[attr-defined]


@pytest.mark.parametrize("backend", ALL)
def test_late_measurements_recompute_the_lateral_linearization_as_in_order_arrival(backend: str) -> None:
    """Lateral factor on, a short window that has slid (its checkpoint holds lateral factors): a late
    fix between two pose states and a late pose give what in-order arrival gives, and differ from the
    factor off (so the factor is really there)."""
    rng = np.random.default_rng(5)
    cov = np.diag([1e-4, 1e-4, 1e-3])
    meas = []
    for k in range(12):
        yaw = 0.3 + 0.2 * k
        xy = np.array([np.cos(yaw), np.sin(yaw)]) * 2.0
        meas.append((float(k), "fix", xy + rng.normal(0.0, 0.1, 2)))
        if k >= 2:
            meas.append((float(k), "pose", np.r_[xy + 0.05, yaw + np.pi / 2 + 0.3]))
    late = [(9.5, "pose", np.array([-0.6, 1.9, 3.7])), (10.5, "fix", np.array([0.1, 2.0]))]

    def run(sigma: float | None, items: list) -> object:
        sm = make_smoother(config(backend, window=3, lateral_sigma_mps=sigma))
        b = None
        for t, kind, z in items:
            b = sm.update(t, z) if kind == "fix" else sm.update_pose(t, z, cov)
        return b

    ordered = sorted([*meas, *late], key=lambda m: m[0])  # stable: equal times keep their order
    got = run(0.05, [*meas, *late])
    assert_full_match(got, run(0.05, ordered))  # type: ignore[arg-type]
    off = run(None, [*meas, *late])
    assert np.max(np.abs(got.full_mean - off.full_mean)) > 1e-3  # type: ignore[attr-defined]


@pytest.mark.parametrize("backend", ALL)
def test_late_measurements_recompute_the_anchor_turn_rate_as_in_order_arrival(backend: str) -> None:
    """Turning anchor, a short window that has slid (its checkpoint holds turning anchor factors): a late
    fix and a late pose give what in-order arrival gives, and differ from the random-walk anchor."""
    rng = np.random.default_rng(6)
    cov = np.diag([1e-4, 1e-4, 1e-3])
    a = np.array([0.12, -0.09])
    meas = []
    for k in range(12):
        yaw = 0.3 + 0.25 * k
        c, s = np.cos(yaw), np.sin(yaw)
        xy = np.array([c, s]) * 2.0
        meas.append((float(k), "fix", xy + rng.normal(0.0, 0.1, 2)))
        if k >= 2:
            b_xy = np.array([[c, -s], [s, c]]) @ a
            meas.append((float(k), "pose", np.r_[xy + b_xy, yaw + np.pi / 2 + 0.3]))
    late = [(9.5, "pose", np.array([-0.6, 1.9, 3.7])), (10.5, "fix", np.array([0.1, 2.0]))]

    def run(turns: bool, items: list) -> object:
        sm = make_smoother(config(backend, window=3, anchor_turns=turns))
        b = None
        for t, kind, z in items:
            b = sm.update(t, z) if kind == "fix" else sm.update_pose(t, z, cov)
        return b

    ordered = sorted([*meas, *late], key=lambda m: m[0])
    got = run(True, [*meas, *late])
    assert_full_match(got, run(True, ordered))  # type: ignore[arg-type]
    still = run(False, [*meas, *late])
    assert np.max(np.abs(got.full_mean[6:8] - still.full_mean[6:8])) > 1e-3  # type: ignore[attr-defined]
