"""Projected ellipsoid areas: closed forms, exact border clipping, behind/straddling cases, and the
fast scorer against the rasterizing reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from planner_helpers import CAM, random_ellipsoids, random_view

from mapping.geometry import planar_T
from planner.ellipsoids import Ellipsoids
from planner.projection import clipped_area, clipped_ellipse_area, project
from planner.raster import raster_areas, ray_hit_counts
from planner.score import view_scores

BOX = (-0.5, CAM.width - 0.5, -0.5, CAM.height - 0.5)


def _sphere(center: tuple[float, float, float], r: float) -> Ellipsoids:
    return Ellipsoids.from_dual(np.array([center]), np.eye(3)[None] * r**2)


def _at_pixel(u: float, v: float, depth: float) -> tuple[float, float, float]:
    """Camera-frame point that projects to pixel (u, v) at the given depth."""
    return ((u - CAM.cx) / CAM.fx * depth, (v - CAM.cy) / CAM.fy * depth, depth)


@given(r=st.floats(0.01, 0.3), d=st.floats(0.8, 3.0))
@settings(max_examples=30, deadline=None)
def test_sphere_head_on_projects_to_the_analytic_disc(r: float, d: float) -> None:
    # the tangent cone of a sphere has half-angle asin(r/d): image radius f * tan(asin(r/d))
    area = project(np.eye(4)[None], _sphere((0.0, 0.0, d), r), CAM).area[0, 0]
    rho = r / np.sqrt(d * d - r * r)
    assert area == pytest.approx(np.pi * CAM.fx * CAM.fy * rho**2, rel=1e-10)


def test_off_axis_sphere_area_matches_the_general_conic_formula() -> None:
    # off axis the image is a true ellipse (not a circle): checked against per-pixel ray casting
    ell = _sphere((0.25, -0.1, 1.5), 0.12)
    fast = project(np.eye(4)[None], ell, CAM).area[0, 0]
    ref = raster_areas(np.eye(4)[None], ell, CAM)[0, 0]
    assert fast == pytest.approx(ref, rel=0.01)


@pytest.mark.parametrize(
    ("u", "v", "fraction"),
    [(-0.5, 119.0, 0.5), (319.5, 119.0, 0.5), (-0.5, -0.5, 0.25), (319.5, 239.5, 0.25), (160.0, -0.5, 0.5)],
)
def test_a_circle_centred_on_the_border_or_a_corner_is_cut_exactly(
    u: float, v: float, fraction: float
) -> None:
    r_pix = 40.0
    area = clipped_ellipse_area(
        np.array([u]), np.array([v]), np.array([r_pix**2]), np.array([0.0]), np.array([r_pix**2]), BOX
    )[0]
    assert area == pytest.approx(fraction * np.pi * r_pix**2, rel=1e-12)


def test_a_circular_segment_cut_by_one_border_has_the_closed_form_area() -> None:
    r, h = 50.0, 20.0  # centre 20 px inside the left border: the cut-off cap has angle 2 acos(h/r)
    theta = 2 * np.arccos(h / r)
    cap = 0.5 * r * r * (theta - np.sin(theta))
    area = clipped_ellipse_area(
        np.array([-0.5 + h]), np.array([120.0]), np.array([r * r]), np.array([0.0]), np.array([r * r]), BOX
    )[0]
    assert area == pytest.approx(np.pi * r * r - cap, rel=1e-12)


@given(
    u=st.floats(-400, 700),
    v=st.floats(-300, 500),
    a=st.floats(2, 500),
    b=st.floats(2, 500),
    ang=st.floats(0, np.pi),
)
@settings(max_examples=60, deadline=None)
def test_clipped_area_is_between_zero_and_both_the_ellipse_and_the_image(
    u: float, v: float, a: float, b: float, ang: float
) -> None:
    c, s = np.cos(ang), np.sin(ang)
    E = np.array([[c, -s], [s, c]]) @ np.diag([a * a, b * b]) @ np.array([[c, s], [-s, c]])
    area = clipped_ellipse_area(np.array([u]), np.array([v]), E[0, 0:1], E[0, 1:2], E[1, 1:2], BOX)[0]
    assert -1e-9 <= area <= min(np.pi * a * b, CAM.width * CAM.height) * (1 + 1e-9)


def test_rectangle_inside_a_huge_ellipse_gives_the_whole_image() -> None:
    area = clipped_ellipse_area(
        np.array([160.0]), np.array([120.0]), np.array([1e8]), np.array([0.0]), np.array([1e8]), BOX
    )[0]
    assert area == pytest.approx(CAM.width * CAM.height, rel=1e-12)


def test_an_ellipsoid_behind_the_camera_scores_zero() -> None:
    ell = _sphere((0.0, 0.0, -1.5), 0.3)
    proj = project(np.eye(4)[None], ell, CAM)
    assert proj.area[0, 0] == 0.0 and proj.behind[0, 0]
    assert view_scores(np.eye(4)[None], ell, Ellipsoids.empty(), CAM, 0.5)[0] == 0.0


def test_an_ellipsoid_outside_the_field_of_view_scores_zero() -> None:
    proj = project(np.eye(4)[None], _sphere((3.0, 0.0, 1.0), 0.2), CAM)
    assert proj.area[0, 0] == 0.0 and not proj.behind[0, 0]


def test_straddling_and_enclosing_ellipsoids_are_counted_by_ray_casting() -> None:
    # the camera inside an ellipsoid sees it in every pixel; a straddling one is counted exactly
    inside = _sphere((0.0, 0.0, 0.1), 0.5)
    straddle = Ellipsoids.from_dual(np.array([[0.0, 0.05, 0.0]]), (np.diag([0.2, 0.03, 0.5]) ** 2)[None])
    for ell, expect_full in ((inside, True), (straddle, False)):
        proj = project(np.eye(4)[None], ell, CAM)
        assert proj.straddling[0, 0]
        ref = raster_areas(np.eye(4)[None], ell, CAM)[0, 0]
        assert proj.area[0, 0] == pytest.approx(ref, rel=0.02)  # every 2nd pixel in u and v
        assert (
            ray_hit_counts(ell.centers, ell.shape, CAM, stride=1)[0] == ref
        )  # full resolution IS the reference
        assert (ref == CAM.width * CAM.height) == expect_full
        assert 0 < ref


def test_fast_areas_agree_with_the_raster_reference_within_one_percent_on_random_scenes() -> None:
    rng = np.random.default_rng(2024)
    total_fast = total_ref = 0.0
    clipped = 0
    for _ in range(6):
        ell = random_ellipsoids(rng, 15)
        views = np.stack([random_view(rng, (0.8, 2.0)) for _ in range(6)])
        proj = project(views, ell, CAM)
        ref = raster_areas(views, ell, CAM)
        total_fast += proj.area.sum()
        total_ref += ref.sum()
        clipped += int(proj.clipped.sum())
        # per pair the difference is a boundary effect of at most a few pixels per unit perimeter
        big = ref > 2000
        np.testing.assert_allclose(proj.area[big], ref[big], rtol=0.03)
    assert clipped > 20  # the scenes really exercise the border
    assert abs(total_fast - total_ref) <= 0.01 * total_ref


def test_fast_scorer_picks_the_raster_best_candidate_in_99_percent_of_random_sets() -> None:
    rng = np.random.default_rng(99)
    agree = trials = 0
    for _ in range(20):
        frontier, occupied = random_ellipsoids(rng, 6), random_ellipsoids(rng, 6)
        for _ in range(5):
            views = np.stack([random_view(rng, (0.9, 2.0)) for _ in range(6)])
            fast = view_scores(views, frontier, occupied, CAM, 0.5)
            ref = view_scores(views, frontier, occupied, CAM, 0.5, method="raster")
            agree += int(np.argmax(fast) == np.argmax(ref))
            trials += 1
    assert agree >= 0.99 * trials


def test_depth_rank_weights_follow_alpha_powers_over_all_ellipsoids() -> None:
    # three equal spheres at depths 1, 2, 1.5 m: weights 1, alpha^2, alpha (ranked over both sets)
    centers = [_at_pixel(100, 120, 1.0), _at_pixel(160, 120, 2.0), _at_pixel(220, 120, 1.5)]
    r = 0.05
    frontier = Ellipsoids.from_dual(np.array(centers[:2]), np.eye(3)[None].repeat(2, 0) * r**2)
    occupied = Ellipsoids.from_dual(np.array(centers[2:]), np.eye(3)[None] * r**2)
    T = np.eye(4)[None]
    areas = project(
        T, Ellipsoids.from_dual(np.array(centers), np.eye(3)[None].repeat(3, 0) * r**2), CAM
    ).area[0]
    expected = areas[0] * 1.0 + areas[1] * 0.25 - areas[2] * 0.5
    assert view_scores(T, frontier, occupied, CAM, 0.5)[0] == pytest.approx(expected, rel=1e-12)


def test_scores_are_invariant_to_moving_object_and_camera_together() -> None:
    rng = np.random.default_rng(1)
    frontier, occupied = random_ellipsoids(rng, 5), random_ellipsoids(rng, 5)
    T_cam_obj = random_view(rng)
    shift = planar_T(0.7, -1.2, 0.4)  # the same relative pose reached through another world frame
    T_world_obj, T_world_cam = shift, shift @ np.linalg.inv(T_cam_obj)
    T_rel = np.linalg.inv(T_world_cam) @ T_world_obj
    a = view_scores(T_cam_obj[None], frontier, occupied, CAM, 0.5)[0]
    b = view_scores(T_rel[None], frontier, occupied, CAM, 0.5)[0]
    assert a == pytest.approx(b, rel=1e-9, abs=1e-9)


@given(
    u=st.floats(-300, 600),
    v=st.floats(-300, 500),
    a=st.floats(2, 400),
    b=st.floats(2, 400),
    ang=st.floats(0, np.pi),
)
@settings(max_examples=80, deadline=None)
def test_closed_form_cap_clipping_equals_the_general_polygon_formula(
    u: float, v: float, a: float, b: float, ang: float
) -> None:
    c, s = np.cos(ang), np.sin(ang)
    E = np.array([[c, -s], [s, c]]) @ np.diag([a * a, b * b]) @ np.array([[c, s], [-s, c]])
    args = (np.array([u]), np.array([v]), E[0, 0:1], E[0, 1:2], E[1, 1:2], BOX)
    hx, hy = np.sqrt(E[0, 0]), np.sqrt(E[1, 1])
    meets = (u + hx > BOX[0]) and (u - hx < BOX[1]) and (v + hy > BOX[2]) and (v - hy < BOX[3])
    if meets:  # clipped_area is only used for ellipses whose bounding box meets the image
        assert clipped_area(*args)[0] == pytest.approx(clipped_ellipse_area(*args)[0], rel=1e-9, abs=1e-6)


def test_border_blind_areas_bound_the_exact_ones_and_agree_away_from_the_border() -> None:
    rng = np.random.default_rng(5)
    ell = random_ellipsoids(rng, 12)
    views = np.stack([random_view(rng, (0.8, 1.6)) for _ in range(10)])
    exact, blind = project(views, ell, CAM), project(views, ell, CAM, exact_clipping=False)
    assert np.all(blind.area >= exact.area - 1e-9)
    free = ~exact.clipped & ~exact.straddling
    np.testing.assert_array_equal(blind.area[free], exact.area[free])
    assert np.any(blind.area[exact.clipped] > exact.area[exact.clipped] + 1.0)


def test_many_straddling_pairs_are_counted_in_one_batch_close_to_the_reference() -> None:
    rng = np.random.default_rng(8)
    ell = random_ellipsoids(rng, 10, spread_m=0.3)
    views = np.stack([random_view(rng, (0.25, 0.6)) for _ in range(8)])  # cameras among the ellipsoids
    proj = project(views, ell, CAM)
    assert proj.straddling.sum() >= 5
    ref = raster_areas(views, ell, CAM)
    s = proj.straddling
    assert abs(proj.area[s].sum() - ref[s].sum()) <= 0.01 * ref[s].sum()
