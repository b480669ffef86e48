"""A refused frame kept and registered once the map has grown (``retry_refused``), and its late pose
inserted at its own time in the smoother."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import open3d as o3d
import pytest
from mapping_render import render_depth, ring_pose

from estimator.smoother import Smoother, SmootherConfig
from mapping import VoxelMap
from mapping.camera import Camera
from mapping.errors import InvalidInputError
from mapping.fusion import depth_to_points
from mapping.geometry import planar_T
from mapping.registration import RegistrationConfig, register_points
from planner.map_frame import MapFrameTracker
from sim.meshes import load_target

CAM = Camera()
TRUTH = np.array([2.0, -1.0, 0.7])  # T_world_map of every new frame
PRED = TRUTH + np.array([0.02, -0.02, math.radians(2.0)])
COV = np.diag([0.05**2, 0.05**2, math.radians(10.0) ** 2])
#: views (rad, object frame): the map's own, the one refused at first, the one that grows the map
MAP_VIEWS, FAR, BRIDGE = (0.0, 0.5), 2.3, 1.2


@pytest.fixture(scope="module")
def bunny() -> list[o3d.geometry.TriangleMesh]:
    t = load_target("bunny", 0.9, None)
    return [
        o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(t.vertices.copy()),
            o3d.utility.Vector3iVector(t.triangles.astype(np.int32).copy()),
        )
    ]


def _tracker(meshes: list[o3d.geometry.TriangleMesh], retry: int) -> MapFrameTracker:
    tr = MapFrameTracker(VoxelMap(), RegistrationConfig(retry_refused=retry))
    for a in MAP_VIEWS:
        T = ring_pose(a)
        depth = render_depth(meshes, T, CAM)
        tr.surface.voxel_map.integrate(depth, CAM.K, T)
        tr.surface.add(depth_to_points(depth, CAM.K, T))
    return tr


def _view(meshes: list[o3d.geometry.TriangleMesh], a: float) -> tuple[np.ndarray, np.ndarray]:
    return render_depth(meshes, ring_pose(a), CAM), planar_T(*TRUTH) @ ring_pose(a)


def test_refused_frame_is_registered_once_the_map_has_grown(bunny: list) -> None:
    tr = _tracker(bunny, retry=4)
    far = tr.fuse(*_view(bunny, FAR)[:1], CAM.K, _view(bunny, FAR)[1], PRED, COV, anchor_prior=True, t_s=1.0)
    assert not far.fused and far.registration is not None and not far.registration.accepted
    assert tr.kept == 1
    grow = tr.fuse(*_view(bunny, BRIDGE)[:1], CAM.K, _view(bunny, BRIDGE)[1], PRED, COV, t_s=2.0)
    assert grow.registration is not None and grow.registration.accepted
    assert len(grow.late) == 1 and tr.kept == 0
    late = grow.late[0]
    assert late.t_s == 1.0 and late.registration.accepted
    assert math.hypot(*(late.registration.pose[:2] - TRUTH[:2])) < 0.005
    assert abs(math.degrees(late.registration.pose[2] - TRUTH[2])) < 0.5
    assert late.stats.points_used > 0 and tr.counts["retry_accepted"] == 1
    assert "late_registrations" in grow.to_record()


def test_late_registration_equals_registering_in_order_against_the_same_map(bunny: list) -> None:
    """The retry is the registration the frame gets against the grown map from the corrected
    prediction: the same pose, bit for bit, as registering it then directly."""
    tr = _tracker(bunny, retry=4)
    depth_far, T_far = _view(bunny, FAR)
    tr.fuse(depth_far, CAM.K, T_far, PRED, COV, anchor_prior=True, t_s=1.0)
    ref = _tracker(bunny, retry=0)
    depth_b, T_b = _view(bunny, BRIDGE)
    grow = tr.fuse(depth_b, CAM.K, T_b, PRED, COV, t_s=2.0)
    ref_grow = ref.fuse(depth_b, CAM.K, T_b, PRED, COV, t_s=2.0)
    assert ref_grow.registration is not None and grow.registration is not None
    np.testing.assert_array_equal(ref_grow.registration.pose, grow.registration.pose)
    T_corr = planar_T(*grow.registration.pose) @ np.linalg.inv(planar_T(*PRED))
    T_pred = T_corr @ planar_T(*PRED)
    pred = np.array([T_pred[0, 3], T_pred[1, 3], math.atan2(T_pred[1, 0], T_pred[0, 0])])
    direct = register_points(
        depth_to_points(depth_far, CAM.K, T_far, ref.surface.voxel_map.config.max_range_m),
        ref.surface,
        pred,
        COV,
        ref.config,
    )
    np.testing.assert_allclose(grow.late[0].registration.pose, direct.pose, atol=1e-12)


def test_kept_frames_are_bounded_and_off_by_default(bunny: list) -> None:
    tr = _tracker(bunny, retry=1)
    for t in (1.0, 2.0):
        tr.fuse(*_view(bunny, FAR)[:1], CAM.K, _view(bunny, FAR)[1], PRED, COV, anchor_prior=True, t_s=t)
    assert tr.kept == 1 and tr.counts["retry_dropped"] == 1
    off = _tracker(bunny, retry=0)
    off.fuse(*_view(bunny, FAR)[:1], CAM.K, _view(bunny, FAR)[1], PRED, COV, anchor_prior=True, t_s=1.0)
    assert off.kept == 0


@pytest.mark.parametrize("bad", [-1, 1.5, True, "2"])
def test_bad_retry_bound_is_a_one_line_error(bad: object) -> None:
    with pytest.raises(InvalidInputError, match="retry_refused"):
        replace(RegistrationConfig(), retry_refused=bad)


@pytest.mark.parametrize("backend", ["batch", "isam2"])
def test_late_pose_lands_at_its_own_time_and_equals_the_in_order_result(backend: str) -> None:
    """Fixes every second; registrations at t = 2 and t = 4. Given in order, or the t = 2 one after
    the t = 4 one (a kept frame registered late): the same belief."""
    cov = np.diag([0.002**2, 0.002**2, math.radians(0.3) ** 2])

    def fix(k: int) -> np.ndarray:
        return np.array([0.5 * k, 0.1 * k])

    def pose(k: int) -> np.ndarray:
        return np.array([0.5 * k + 0.03, 0.1 * k - 0.02, 0.2 + 0.01 * k])

    def run(late: bool) -> tuple[np.ndarray, np.ndarray]:
        sm = Smoother(SmootherConfig(backend=backend))
        b = None
        for k in range(6):
            b = sm.update(float(k), fix(k))
            if k == 2 and not late:
                sm.update_pose(2.0, pose(2), cov)
            if k == 4:
                sm.update_pose(4.0, pose(4), cov)
                if late:
                    sm.update_pose(2.0, pose(2), cov)
        assert b is not None and b.t == 5.0
        return b.mean, b.cov

    m_in, c_in = run(late=False)
    m_late, c_late = run(late=True)
    np.testing.assert_allclose(m_late, m_in, rtol=0, atol=1e-9)
    np.testing.assert_allclose(c_late, c_in, rtol=0, atol=1e-9)
