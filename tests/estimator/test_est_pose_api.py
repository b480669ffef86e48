"""``Smoother.update_pose`` and the pose accessors of ``Belief``: bad input refused without a state
change, the first pose in closed form, yaw unwrapping across +-pi, map pose = object pose + anchor,
serialisation, config validation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from est_helpers import GTSAM_BACKENDS, config, kalman_twin
from pose_helpers import assert_full_match

from estimator import (
    Belief,
    ConfigError,
    EstimatorError,
    InvalidMeasurementError,
    NotInitializedError,
    SmootherConfig,
    make_smoother,
)
from estimator.pose_model import H_MAP, full_process_noise, full_transition, lateral_row, wrap_angle

ALL = (*GTSAM_BACKENDS, "kalman")
COV = np.diag([1e-3, 1e-3, 1e-2])

BAD_POSES = [
    ((math.nan, [1.0, 0.0, 0.0], COV), "time"),
    ((9.0, [math.nan, 0.0, 0.0], COV), "finite"),
    ((9.0, [0.0, 0.0, math.inf], COV), "finite"),
    ((9.0, [0.0, 0.0], COV), "shape"),
    ((9.0, [[0.0, 0.0, 0.0]], COV), "shape"),
    ((9.0, "abc", COV), "pose"),
    ((9.0, [0.0, 0.0, 0.0], np.diag([1e-3, 1e-3])), "shape"),
    ((9.0, [0.0, 0.0, 0.0], [1e-3, 1e-3, 1e-2]), "shape"),
    ((9.0, [0.0, 0.0, 0.0], np.diag([1e-3, 1e-3, math.nan])), "finite"),
    ((9.0, [0.0, 0.0, 0.0], COV + np.array([[0, 1e-4, 0], [0, 0, 0], [0, 0, 0]])), "symmetric"),
    ((9.0, [0.0, 0.0, 0.0], np.diag([1e-3, -1e-3, 1e-2])), "positive definite"),
    ((9.0, [0.0, 0.0, 0.0], np.diag([1e-3, 0.0, 1e-2])), "positive definite"),
    ((9.0, [0.0, 0.0, 0.0], np.array([[1e-2, 1e-2, 0], [1e-2, 1e-2, 0], [0, 0, 1e-2]])), "positive definite"),
    ((9.0, [0.0, 0.0, 0.0], np.diag([1e-10, 1e-3, 1e-2])), "floor"),  # sigma 1e-5 m < 1e-4 m
    ((9.0, [0.0, 0.0, 0.0], np.diag([1e-3, 1e-3, 1e-10])), "floor"),  # sigma 1e-5 rad
    # each axis fine, but x and y nearly collinear: a 1e-5 m sigma across the correlation
    ((9.0, [0.0, 0.0, 0.0], np.array([[1e-2, 1e-2 - 1e-10, 0], [1e-2 - 1e-10, 1e-2, 0], [0, 0, 1e-2]])),
     "floor"),
    ((9.0, [0.0, 0.0, 0.0], [["a", 0, 0], [0, 1, 0], [0, 0, 1]]), "pose cov"),
]


@pytest.mark.parametrize("backend", ALL)
@pytest.mark.parametrize("tracking", [False, True])
def test_bad_pose_input_is_refused_without_a_state_change(backend: str, tracking: bool) -> None:
    sm = make_smoother(config(backend, window=4))
    ref = kalman_twin(sm)
    for k in range(5):
        for s in (sm, ref):
            s.update(float(k), [0.5 * k, 0.1 * k])
            if tracking and k >= 3:
                s.update_pose(float(k), [0.5 * k, 0.1 * k, 0.2], COV)
    before, n = sm.latest, sm.n_updates
    for args, words in BAD_POSES:
        with pytest.raises(InvalidMeasurementError) as exc:
            sm.update_pose(*args)  # type: ignore[arg-type]
        assert words in str(exc.value) and "\n" not in str(exc.value), (words, str(exc.value))
        assert exc.value.reason == "invalid_measurement" and isinstance(exc.value, EstimatorError)
        assert sm.latest is before and sm.n_updates == n and sm.pose_tracking == tracking
    for k in range(5, 10):  # still working, still exact
        for s in (sm, ref):
            s.update(float(k), [0.5 * k, 0.1 * k])
        assert_full_match(sm.update_pose(k + 0.5, [0.5 * k, 0.1 * k, 0.2], COV),
                          ref.update_pose(k + 0.5, [0.5 * k, 0.1 * k, 0.2], COV))


@pytest.mark.parametrize("backend", ALL)
def test_a_pose_before_any_fix_is_not_initialized(backend: str) -> None:
    sm = make_smoother(config(backend))
    with pytest.raises(NotInitializedError):
        sm.update_pose(0.0, [0.0, 0.0, 0.0], COV)
    assert sm.latest is None and sm.n_updates == 0 and not sm.pose_tracking


@pytest.mark.parametrize("backend", ALL)
@pytest.mark.parametrize("lateral", [None, 0.1])
def test_first_pose_is_the_closed_form_update_of_the_augmented_prior(
    backend: str, lateral: float | None
) -> None:
    """Posterior = (P0^-1 + H^T R^-1 H + l l^T / sigma_lat^2)^-1 with P0 = blockdiag(4-state belief,
    heading/anchor prior) and, with the lateral factor, its row ``l`` linearized at the augmented mean."""
    cfg = config(
        backend, init_yaw_var=0.8, init_yaw_rate_var=0.1, anchor_sigma_xy_m=0.2, anchor_sigma_yaw_rad=0.3,
        lateral_sigma_mps=lateral,
    )
    sm = make_smoother(cfg)
    for k in range(4):
        b4 = sm.update(float(k), [0.4 * k, 0.3 * k])
    R = np.array([[4e-4, 1e-4, 2e-4], [1e-4, 9e-4, -1e-4], [2e-4, -1e-4, 4e-3]])
    z = np.array([1.3, 0.85, 0.9])
    mu0 = np.r_[b4.mean, b4.heading_rad, 0.0, 0.0, 0.0, 0.0]
    P0 = np.zeros((9, 9))
    P0[:4, :4] = b4.cov
    P0[4:, 4:] = np.diag([0.8, 0.1, 0.04, 0.04, 0.09])
    info = np.linalg.inv(P0) + H_MAP.T @ np.linalg.solve(R, H_MAP)
    vec = np.linalg.solve(P0, mu0) + H_MAP.T @ np.linalg.solve(R, z)
    if lateral is not None:
        row, rhs = lateral_row(b4.heading_rad, b4.mean[2:4])
        info += np.outer(row, row) / lateral**2
        vec += row * rhs / lateral**2
    P = np.linalg.inv(info)
    mu = P @ vec
    b = sm.update_pose(3.0, z, R)
    assert b.pose_tracking and sm.pose_tracking and b.t == 3.0
    np.testing.assert_allclose(b.full_mean, mu, atol=1e-10)
    np.testing.assert_allclose(b.full_cov, P, atol=1e-10)
    assert np.array_equal(b.mean, b.full_mean[:4]) and np.array_equal(b.cov, b.full_cov[:4, :4])  # type: ignore[index]


@pytest.mark.parametrize("backend", ALL)
def test_yaw_is_unwrapped_across_pi_and_any_2pi_offset_changes_nothing(backend: str) -> None:
    """An object turning through +-pi, poses wrapped to [-pi, pi): the heading state is continuous,
    object_pose() wraps it, and adding 2 pi k to measured yaws gives the same estimate."""
    rng = np.random.default_rng(8)
    a, b = make_smoother(config(backend)), make_smoother(config(backend))
    yaw0, omega, anchor_yaw = 2.6, 0.4, 0.05
    for k in range(16):
        t = float(k)
        yaw = yaw0 + omega * t
        xy = [math.cos(yaw), math.sin(yaw)]
        za = a.update(t, xy)
        zb = b.update(t, xy)
        if k >= 2:
            z_yaw = wrap_angle(yaw + anchor_yaw + float(rng.normal(0.0, 0.01)))
            za = a.update_pose(t, [xy[0], xy[1], z_yaw], COV)
            zb = b.update_pose(t, [xy[0], xy[1], z_yaw + 2.0 * math.pi * int(rng.integers(-3, 4))], COV)
        assert_full_match(za, zb, atol=1e-10)
        if k == 2:
            first = float(za.full_mean[4] + za.full_mean[8])  # type: ignore[index]
    theta, omega_est, btheta = za.full_mean[4], za.full_mean[5], za.full_mean[8]  # type: ignore[index]
    true_yaw = yaw0 + omega * 15.0  # = 8.6 rad: two wraps past +pi
    assert abs(wrap_angle(theta + btheta - (true_yaw + anchor_yaw))) < 0.03
    # continuous: the map yaw grew by omega * 13 s = 5.2 rad across +-pi, with no 2 pi jump
    assert abs((theta + btheta - first) - omega * 13.0) < 0.05
    assert abs(omega_est - omega) < 0.02  # no jump of 2 pi anywhere in the heading process
    assert -math.pi <= za.object_pose()[2] < math.pi and -math.pi <= za.map_pose()[2] < math.pi
    assert abs(wrap_angle(za.map_pose()[2] - (true_yaw + anchor_yaw))) < 0.03


def test_map_pose_is_object_pose_plus_anchor_and_its_covariances() -> None:
    sm = make_smoother(config("kalman"))
    for k in range(4):
        sm.update(float(k), [0.5 * k, 0.0])
    b = sm.update_pose(3.0, [1.6, 0.1, 0.3], COV)
    fm, fc = b.full_mean, b.full_cov
    assert fm is not None and fc is not None
    np.testing.assert_allclose(b.object_pose(), [fm[0], fm[1], wrap_angle(fm[4])], atol=0)
    expected = [fm[0] + fm[6], fm[1] + fm[7], wrap_angle(fm[4] + fm[8])]
    np.testing.assert_allclose(b.map_pose(), expected, atol=1e-15)
    idx_obj, jac_map = [0, 1, 4], H_MAP
    np.testing.assert_allclose(b.object_pose_cov(), fc[np.ix_(idx_obj, idx_obj)], atol=0)
    np.testing.assert_allclose(b.map_pose_cov(), jac_map @ fc @ jac_map.T, atol=1e-15)
    # samples of the map pose: mean and covariance of the map-pose Gaussian (law of large numbers)
    s = b.sample_map_poses(20000, np.random.default_rng(1))
    assert s.shape == (20000, 3) and np.all(np.abs(s[:, 2]) <= math.pi)
    tol = 4 * np.sqrt(np.diag(b.map_pose_cov()) / 2e4).max()
    np.testing.assert_allclose(s.mean(axis=0), b.map_pose(), atol=tol)
    d = np.sqrt(np.diag(b.map_pose_cov()))
    assert np.all(np.abs(np.cov(s.T) - b.map_pose_cov()) <= 5.0 * np.outer(d, d) * np.sqrt(2.0 / 2e4))


def test_nominal_heading_pose_cov_before_pose_tracking() -> None:
    """Before any pose: yaw variance of atan2(vy, vx) to first order; uniform below the speed threshold."""
    cov = np.diag([0.01, 0.02, 0.04, 0.09])
    moving = Belief(t=0.0, mean=[0.0, 0.0, 1.0, 0.0], cov=cov)  # type: ignore[arg-type]
    c = moving.object_pose_cov()
    assert c[2, 2] == pytest.approx(0.09) and c[0, 0] == 0.01 and c[1, 1] == 0.02
    still = Belief(t=0.0, mean=[0.0, 0.0, 0.01, 0.0], cov=cov, prev_heading_rad=1.0)  # type: ignore[arg-type]
    assert still.object_pose_cov()[2, 2] == pytest.approx(math.pi**2 / 3) and still.object_pose()[2] == 1.0


@pytest.mark.parametrize("backend", ALL)
def test_predict_of_a_tracked_belief_is_the_9_state_closed_form(backend: str) -> None:
    sm = make_smoother(config(backend, q_yaw=0.2, q_anchor=1e-3, q_anchor_yaw=1e-4))
    for k in range(4):
        sm.update(float(k), [0.5 * k, 0.0])
    b = sm.update_pose(3.0, [1.6, 0.1, 0.3], COV)
    p = sm.predict(4.5)
    phi, Q = full_transition(1.5), full_process_noise(1.5, b.q_c, 0.2, 1e-3, 1e-4)
    np.testing.assert_allclose(p.full_mean, phi @ b.full_mean, atol=1e-14)  # type: ignore[operator]
    np.testing.assert_allclose(p.full_cov, phi @ b.full_cov @ phi.T + Q, atol=1e-14)  # type: ignore[operator]
    assert p.prev_heading_rad == b.heading_rad and p.q_yaw == 0.2 and p.pose_tracking


@pytest.mark.parametrize("tracking", [False, True])
def test_belief_round_trips_through_to_dict_and_json_exactly(tracking: bool) -> None:
    sm = make_smoother(config("isam2"))
    for k in range(4):
        b = sm.update(float(k), [0.5 * k + 0.1234567, 0.1])
    if tracking:
        b = sm.update_pose(3.0, [1.6, 0.1, 0.3], COV)
    d = json.loads(json.dumps(b.to_dict()))
    c = Belief.from_dict(d)
    assert ("full_mean" in d) == tracking and c.pose_tracking == tracking
    names = ("t", "q_c", "prev_heading_rad", "min_speed_mps", "backend", "q_yaw", "q_anchor", "q_anchor_yaw")
    for name in names:
        assert getattr(c, name) == getattr(b, name)
    assert np.array_equal(c.mean, b.mean) and np.array_equal(c.cov, b.cov)
    if tracking:
        assert np.array_equal(c.full_mean, b.full_mean) and np.array_equal(c.full_cov, b.full_cov)  # type: ignore[arg-type]
    assert np.array_equal(c.map_pose(), b.map_pose())


def test_belief_rejects_inconsistent_or_malformed_pose_fields() -> None:
    b = make_smoother(config("kalman")).update(0.0, [0.0, 0.0])
    good = make_smoother(config("kalman"))
    good.update(0.0, [0.0, 0.0])
    t = good.update_pose(0.0, [0.0, 0.0, 0.1], COV).to_dict()
    bad = [
        {**b.to_dict(), "full_mean": [0.0] * 9},  # full_cov missing
        {**t, "full_mean": [1.0, *t["full_mean"][1:]]},  # leading block differs from mean
        {**t, "full_mean": t["full_mean"][:8]},
        {**t, "full_cov": [[math.nan] * 9] * 9},
        {**t, "q_yaw": -1.0},
        {**t, "extra": 1},
        {k: v for k, v in t.items() if k != "t"},
        {**t, "mean": "abc"},
    ]
    for d in bad:
        with pytest.raises(ConfigError):
            Belief.from_dict(d)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"backend": "isam2", "q_yaw": 0.0}, "smoother.q_yaw"),
        ({"backend": "batch", "q_anchor": 0.0}, "smoother.q_anchor"),
        ({"q_anchor_yaw": -1.0}, "smoother.q_anchor_yaw"),
        ({"init_yaw_var": 0.0}, "smoother.init_yaw_var"),
        ({"anchor_sigma_xy_m": math.inf}, "smoother.anchor_sigma_xy_m"),
        ({"min_pose_sigma_rad": -1e-3}, "smoother.min_pose_sigma_rad"),
    ],
)
def test_pose_config_is_validated(kw: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as exc:
        SmootherConfig(**kw)  # type: ignore[arg-type]
    assert str(exc.value).startswith(field)


def test_make_smoother_takes_pose_keywords_and_refuses_unknown_ones() -> None:
    sm = make_smoother("kalman", q_c=0.01, meas_sigma=0.1, q_yaw=0.0, anchor_sigma_xy_m=0.3)
    assert sm.config.q_yaw == 0.0 and sm.config.anchor_sigma_xy_m == 0.3
    with pytest.raises(ConfigError, match="q_yawn"):
        make_smoother("kalman", q_c=0.01, meas_sigma=0.1, q_yawn=0.1)
    with pytest.raises(ConfigError, match="not both"):
        make_smoother(SmootherConfig(), q_yaw=0.1)  # type: ignore[call-overload]
