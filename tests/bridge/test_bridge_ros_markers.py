"""The native node's RViz markers of a plan: candidates, the chosen view, the predicted belief's 2-sigma
ellipse, the Monte Carlo samples and the ellipsoid proxy, each rebuilt from the marker (its pose, scale)
and compared with the geometry it draws; the array serializes with rclpy as a real MarkerArray."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="the ros extra: pip install 'mua-nbv[ros]'")

from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from bridge.ros import markers, plan_view
from bridge.wire.ros_sensors import R_from_quaternion, encode_point_cloud
from estimator.belief import Belief
from mapping.geometry import planar_T
from planner import Candidate, EllipsoidProxy, PlannerConfig, PlanResult
from planner.proxy import VoxelSets

pytestmark = pytest.mark.bridge


def _R(m: Marker) -> np.ndarray:
    o = m.pose.orientation
    return R_from_quaternion(o.x, o.y, o.z, o.w)


def _belief() -> Belief:
    cov = np.diag([0.04, 0.01, 0.02, 0.02])
    cov[0, 1] = cov[1, 0] = 0.012
    return Belief(t=3.0, mean=np.array([1.0, -0.5, 0.4, 0.1]), cov=cov)


def _result(n_samples: int, samples: np.ndarray | None = None) -> PlanResult:
    cands = tuple(
        Candidate(
            (math.cos(a), math.sin(a), a + math.pi), planar_T(math.cos(a), math.sin(a), a), i % 2 == 0, 1.0
        )
        for i, a in enumerate(np.linspace(0, 2 * math.pi, 6, endpoint=False))
    )
    drawn = np.zeros((0, 3)) if samples is None else samples
    return PlanResult(cands[2], 2, 1.0, cands, {}, False, "", "mc", n_samples, drawn)


def _box_sets() -> VoxelSets:
    g = np.arange(-0.15, 0.1501, 0.03)
    occ = np.array([(x, y, z + 0.5) for x in g for y in g[:6] for z in g[:4]])
    front = occ[::7] + np.array([0.0, 0.2, 0.0])
    return VoxelSets(frontier=front, occupied=occ, resolution_m=0.03)


def test_the_belief_ellipse_is_the_2_sigma_position_ellipse_and_the_samples_the_plans_draw() -> None:
    b = _belief()
    drawn = b.sample(np.random.default_rng(7), 25)[:, [0, 1, 2]]  # (x, y, any third column): the plan's
    samples = plan_view.mc_samples_xy(_result(25, drawn))
    assert samples is not None and samples.shape == (25, 2)
    np.testing.assert_array_equal(samples, drawn[:, :2])
    assert plan_view.mc_samples_xy(_result(0)) is None
    ellipse, points = markers.belief_markers(b, samples, 4.0)
    assert (ellipse.ns, ellipse.type, points.ns, points.type) == (
        "belief",
        Marker.CYLINDER,
        "samples",
        Marker.POINTS,
    )
    R = _R(ellipse)[:2, :2]
    half = np.array([ellipse.scale.x, ellipse.scale.y]) / 2.0  # semi-axes: 2 sigma
    np.testing.assert_allclose(R @ np.diag((half / 2.0) ** 2) @ R.T, b.cov[:2, :2], atol=1e-12)
    assert (ellipse.pose.position.x, ellipse.pose.position.y) == (1.0, -0.5)
    np.testing.assert_array_equal(
        [(p.x, p.y, p.z) for p in points.points], np.column_stack([samples, np.zeros(25)])
    )


def test_each_proxy_ellipsoid_is_drawn_as_itself_in_world() -> None:
    proxy = EllipsoidProxy.from_config(PlannerConfig()).fit(_box_sets())
    T = planar_T(2.0, 1.0, 0.7)
    ms = markers.proxy_markers(proxy, T, 4.0)
    assert len(ms) == proxy.frontier.count + proxy.occupied.count > 0
    for m in ms:
        ell = getattr(proxy, m.ns.removeprefix("proxy_"))
        assert m.type == Marker.SPHERE and np.linalg.det(_R(m)) == pytest.approx(1.0)
        c = T[:3, :3] @ ell.centers[m.id] + T[:3, 3]
        np.testing.assert_allclose([m.pose.position.x, m.pose.position.y, m.pose.position.z], c, atol=1e-9)
        R = _R(m)
        A_world = R @ np.diag(4.0 / np.array([m.scale.x, m.scale.y, m.scale.z]) ** 2) @ R.T  # 1 / half^2
        np.testing.assert_allclose(A_world, T[:3, :3] @ ell.shape[m.id] @ T[:3, :3].T, rtol=1e-6, atol=1e-6)


def test_the_proxy_is_fitted_to_the_map_cloud_the_planner_publishes() -> None:
    sets = _box_sets()
    pts = np.concatenate([sets.occupied, sets.frontier]).astype(np.float32)
    labels = np.concatenate([np.full(len(sets.occupied), 2), np.full(len(sets.frontier), 3)]).astype(np.uint8)
    got = plan_view.voxel_sets_of_cloud(encode_point_cloud(1.0, pts, labels), 0.03)
    np.testing.assert_array_equal(got.occupied, sets.occupied.astype(np.float32))
    np.testing.assert_array_equal(got.frontier, sets.frontier.astype(np.float32))
    view = plan_view.PlanView()
    assert view.proxy_of("r0") is None  # no map yet: no proxy
    view.keep_map("r0", encode_point_cloud(1.0, pts, labels))
    assert view.proxy_of("r0").occupied.count >= 1
    view.keep_map("r0", b"\x00\x01\x00\x00 not a cloud")
    assert view.proxy_of("r0") is None  # a bad map draws nothing, and says why in the log


def test_the_plan_markers_are_a_marker_array_ros_reads_back() -> None:
    b = _belief()
    result = _result(10, b.sample(np.random.default_rng(1), 10)[:, :3])
    proxy = EllipsoidProxy.from_config(PlannerConfig()).fit(_box_sets())
    extra = markers.belief_markers(b, plan_view.mc_samples_xy(result), 4.0)
    extra += markers.proxy_markers(proxy, planar_T(1.0, -0.5, 0.2), 4.0)
    K = np.array([[100.0, 0.0, 80.0], [0.0, 100.0, 60.0], [0.0, 0.0, 1.0]])
    arr = markers.plan_markers(result, 4.0, (K, (160, 120)), extra=extra)
    back = deserialize_message(serialize_message(arr), MarkerArray)
    assert back.markers[0].action == Marker.DELETEALL
    namespaces = [m.ns for m in back.markers[1:]]
    assert namespaces[:5] == ["candidates", "chosen", "frustum", "belief", "samples"]
    assert {"proxy_frontier", "proxy_occupied"} <= set(namespaces)
    cands = back.markers[1]
    assert len(cands.points) == 6
    green = [c.g > 0.7 for c in cands.colors]  # float32 colours: feasible green, the others grey
    assert green == [c.feasible for c in result.candidates]
