"""Depth triples joined by stamp: any arrival order, a tolerance, a window past which a lone part is
dropped and counted, and a triple whose parts disagree refused (no rclpy needed: the parts are CDR)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from bridge.errors import CodecError
from bridge.ros.depth_sync import DepthSync
from bridge.wire import ros_sensors as sensors
from mapping.geometry import planar_T

pytestmark = pytest.mark.bridge
K = np.array([[50.0, 0.0, 2.0], [0.0, 50.0, 1.5], [0.0, 0.0, 1.0]])


def _parts(t_img: float, t_info: float | None = None, t_pose: float | None = None, w: int = 4) -> dict:
    depth = np.full((3, w), 1.25, dtype=np.float32)
    T = planar_T(1.0, 2.0, 0.5, 0.4)
    return {
        "image": sensors.encode_depth_image(t_img, depth),
        "camera_info": sensors.encode_camera_info(t_img if t_info is None else t_info, K, 4, 3),
        "camera_pose": sensors.encode_pose_stamped(t_img if t_pose is None else t_pose, T),
    }


@pytest.mark.parametrize(
    "order", [("image", "camera_info", "camera_pose"), ("camera_pose", "camera_info", "image")]
)
def test_a_triple_in_any_order_is_one_frame(order: tuple[str, ...]) -> None:
    sync, parts = DepthSync(), _parts(2.5)
    frames = [sync.add("r", part, parts[part]) for part in order]
    assert frames[:2] == [None, None] and frames[2] is not None
    f = frames[2]
    assert f.t_s == 2.5 and f.seq == 0 and f.depth_m.shape == (3, 4)
    np.testing.assert_array_equal(f.K, K)
    np.testing.assert_allclose(f.T_world_cam, planar_T(1.0, 2.0, 0.5, 0.4), atol=1e-12)


def test_tolerance_and_window() -> None:
    counters: Counter[str] = Counter()
    exact = DepthSync(0.0, 0.5, counters)
    for part, payload in _parts(1.0, t_info=1.01).items():
        assert exact.add("r", part, payload) is None  # 10 ms apart: not a triple with tolerance 0
    assert counters["depth.unmatched"] == 0
    assert exact.add("r", "image", _parts(2.0)["image"]) is None  # 1 s later: the three are stale
    assert counters["depth.unmatched"] == 3
    loose = DepthSync(0.02, 0.5)
    got = [loose.add("r", part, payload) for part, payload in _parts(1.0, 1.01, 0.99).items()]
    assert got[-1] is not None and got[-1].t_s == 1.0


def test_disagreeing_parts_are_refused() -> None:
    sync, parts = DepthSync(), _parts(1.0, w=5)  # the image is 5 wide, the camera info says 4
    sync.add("r", "image", parts["image"])
    sync.add("r", "camera_info", parts["camera_info"])
    with pytest.raises(CodecError, match="does not match camera info"):
        sync.add("r", "camera_pose", parts["camera_pose"])
    with pytest.raises(CodecError):
        sync.add("r", "image", b"\x00\x01\x00\x00garbage")
