"""Candidate geometry (paper Sec. candidate generation) and reachability (paper Eq. reachability)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapping.camera import Camera
from mapping.geometry import rot_z
from planner.candidates import camera_poses, candidate_poses, ellipse_axes, ring_radius
from planner.errors import InvalidInputError
from planner.reachability import fallback_pose, feasible_mask, wrap_angle


def test_isotropic_covariance_gives_a_circle_of_radius_r_off_plus_kappa_sigma() -> None:
    sigma = 0.2
    xy, _ = candidate_poses(np.array([1.0, -2.0]), 0.7, sigma**2 * np.eye(2), 72, 1.7, 2.0)
    radii = np.hypot(xy[:, 0] - 1.0, xy[:, 1] + 2.0)
    np.testing.assert_allclose(radii, 1.7 + 2.0 * sigma, atol=1e-12)


def test_azimuths_are_uniform_and_start_along_the_heading() -> None:
    heading = 0.9
    xy, _ = candidate_poses(np.zeros(2), heading, 0.01 * np.eye(2), 8, 1.0, 0.0)
    az = np.arctan2(xy[:, 1], xy[:, 0])
    np.testing.assert_allclose(wrap_angle(az - heading - 2 * np.pi * np.arange(8) / 8), 0.0, atol=1e-12)


@given(
    heading=st.floats(-np.pi, np.pi),
    s_par=st.floats(0.01, 0.5),
    s_perp=st.floats(0.01, 0.5),
)
@settings(max_examples=40, deadline=None)
def test_anisotropic_covariance_stretches_the_ellipse_along_the_uncertain_axis(
    heading: float, s_par: float, s_perp: float
) -> None:
    # a covariance with sigma s_par along the heading and s_perp across it, in world coordinates
    R = rot_z(heading)[:2, :2]
    cov = R @ np.diag([s_par**2, s_perp**2]) @ R.T
    a, b = ellipse_axes(cov, heading, 1.7, 2.0)
    assert a == pytest.approx(1.7 + 2.0 * s_par, abs=1e-9)
    assert b == pytest.approx(1.7 + 2.0 * s_perp, abs=1e-9)
    xy, _ = candidate_poses(np.array([0.3, 0.4]), heading, cov, 4, 1.7, 2.0)
    local = (xy - [0.3, 0.4]) @ R  # heading-frame coordinates
    np.testing.assert_allclose(local, [[a, 0], [0, b], [-a, 0], [0, -b]], atol=1e-9)


@given(center=st.tuples(st.floats(-5, 5), st.floats(-5, 5)), heading=st.floats(-4, 4))
@settings(max_examples=30, deadline=None)
def test_every_candidate_yaw_points_at_the_predicted_centre(
    center: tuple[float, float], heading: float
) -> None:
    c = np.array(center)
    cov = np.array([[0.04, 0.01], [0.01, 0.02]])
    for shape in ("ellipse", "ring"):
        xy, yaw = candidate_poses(c, heading, cov, 36, 1.7, 2.0, shape)
        to_centre = c - xy
        direction = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
        cross = direction[:, 0] * to_centre[:, 1] - direction[:, 1] * to_centre[:, 0]
        np.testing.assert_allclose(cross, 0.0, atol=1e-9)
        assert np.all((direction * to_centre).sum(axis=1) > 0)


def test_ring_radius_uses_the_largest_eigenvalue() -> None:
    cov = np.array([[0.05, 0.02], [0.02, 0.03]])
    lam_max = 0.04 + np.sqrt(0.01**2 + 0.02**2)  # eigenvalues of [[a, c], [c, b]]: (a+b)/2 +- sqrt(...)
    assert ring_radius(cov, 1.7, 2.0) == pytest.approx(1.7 + 2.0 * np.sqrt(lam_max), rel=1e-12)
    xy, _ = candidate_poses(np.zeros(2), 0.3, cov, 16, 1.7, 2.0, "ring")
    np.testing.assert_allclose(np.hypot(xy[:, 0], xy[:, 1]), 1.7 + 2.0 * np.sqrt(lam_max), atol=1e-12)


def test_camera_poses_apply_the_mount_and_look_along_the_base_yaw() -> None:
    cam = Camera()
    xy = np.array([[1.0, 2.0]])
    T = camera_poses(xy, np.array([0.5]), cam.T_base_cam)[0]
    np.testing.assert_allclose(T[:3, 3], [1.0, 2.0, 0.3], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [np.cos(0.5), np.sin(0.5), 0.0], atol=1e-12)  # optical z = forward
    np.testing.assert_allclose(T[:3, 1], [0.0, 0.0, -1.0], atol=1e-12)  # optical y = down


def test_bad_candidate_inputs_raise_planner_errors() -> None:
    with pytest.raises(InvalidInputError):
        candidate_poses(np.array([np.nan, 0.0]), 0.0, np.eye(2), 8, 1.7, 2.0)
    with pytest.raises(InvalidInputError):
        candidate_poses(np.zeros(2), 0.0, np.eye(3), 8, 1.7, 2.0)
    with pytest.raises(InvalidInputError):
        candidate_poses(np.zeros(2), 0.0, np.eye(2), 8, 1.7, 2.0, "square")


def test_reachability_wraps_yaw_at_plus_minus_pi() -> None:
    xy = np.zeros((4, 2))
    yaw = np.array([-np.pi + 0.05, np.pi - 0.05, 0.0, np.pi / 2])
    ok = feasible_mask(xy, yaw, (0.0, 0.0, np.pi - 0.05), 1.0, 0.2, 1.0)
    # -pi+0.05 is only 0.1 rad away from pi-0.05 once wrapped; the plain difference would be 2pi-0.1
    assert ok.tolist() == [True, True, False, False]


def test_reachability_distance_limit_is_inclusive() -> None:
    xy = np.array([[1.0, 0.0], [1.0 + 1e-6, 0.0], [0.6, 0.8]])
    ok = feasible_mask(xy, np.zeros(3), (0.0, 0.0, 0.0), 0.5, 1.0, 2.0)
    assert ok.tolist() == [True, False, True]


@given(
    robot=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-np.pi, np.pi)),
    target=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    look_at=st.tuples(st.floats(-5, 5), st.floats(-5, 5)),
    v_max=st.floats(0.0, 2.0),
    w_max=st.floats(0.0, 2.0),
)
@settings(max_examples=60, deadline=None)
def test_fallback_pose_is_always_reachable_heads_for_the_target_and_turns_toward_the_object(
    robot: tuple[float, float, float],
    target: tuple[float, float],
    look_at: tuple[float, float],
    v_max: float,
    w_max: float,
) -> None:
    x, y, yaw = fallback_pose(robot, np.array(target), np.array(look_at), v_max, w_max, 1.0)
    assert feasible_mask(np.array([[x, y]]), np.array([yaw]), robot, v_max, w_max, 1.0)[0]
    d_before = np.hypot(target[0] - robot[0], target[1] - robot[1])
    d_after = np.hypot(target[0] - x, target[1] - y)
    assert d_after == pytest.approx(max(d_before - v_max, 0.0), abs=1e-9)
    if np.hypot(look_at[0] - x, look_at[1] - y) > 1e-6:  # the aim from where the robot ends up
        aim = np.arctan2(look_at[1] - y, look_at[0] - x)
        turn_before = abs(float(wrap_angle(aim - robot[2])))
        turn_after = abs(float(wrap_angle(aim - yaw)))
        assert turn_after == pytest.approx(max(turn_before - w_max, 0.0), abs=1e-9)
