"""Our ROS 2 formats checked against ROS 2 itself (the ``ros`` extra's wheels): every message we encode
deserializes with ``rclpy.serialization`` to the same fields, every message rclpy serializes decodes in
ours, and every type hash we put in an rmw_zenoh key equals the one the wheel ships in
``share/<pkg>/msg/<Name>.json``. Also: nothing but ``bridge.ros`` loads rclpy, and a missing extra is one
line naming the install command."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ros extra: pip install 'mua-nbv[ros]'")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from bridge.wire import ros as ros_msgs  # noqa: E402
from bridge.wire import ros_sensors as sensors  # noqa: E402
from bridge.wire.pose import PoseMsg, decode_pose, encode_pose_cdr  # noqa: E402
from bridge.wire.ros_keys import type_hash  # noqa: E402
from estimator.belief import Belief  # noqa: E402
from mapping.geometry import planar_T  # noqa: E402

pytestmark = pytest.mark.bridge
ROOT = Path(__file__).resolve().parents[2]
TYPES = [
    "geometry_msgs/msg/PointStamped",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
    "nav_msgs/msg/Odometry",
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CameraInfo",
    "sensor_msgs/msg/PointCloud2",
    "visualization_msgs/msg/MarkerArray",
    "std_msgs/msg/String",
]


def _rclpy_type(msgtype: str) -> type:
    import importlib

    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _share(msgtype: str) -> Path:
    pkg, kind, name = msgtype.split("/")
    return Path(sys.prefix) / "share" / pkg / kind / f"{name}.json"


@pytest.mark.parametrize("msgtype", TYPES)
def test_type_hash_equals_the_wheels(msgtype: str) -> None:
    shipped = json.loads(_share(msgtype).read_text())["type_hashes"][0]
    assert shipped["type_name"] == msgtype
    assert type_hash(msgtype) == shipped["hash_string"]


def _stamp(msg: object) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9  # type: ignore[attr-defined]


def test_our_messages_deserialize_in_rclpy() -> None:
    from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import CameraInfo, Image, PointCloud2

    p = deserialize_message(ros_msgs.encode_point_stamped(12.25, 1.5, -2.0, "world", 0.5), PointStamped)
    assert (_stamp(p), p.point.x, p.point.y, p.point.z, p.header.frame_id) == (12.25, 1.5, -2.0, 0.5, "world")

    b = Belief(t=3.5, mean=np.array([1.0, 2.0, 0.3, -0.4]), cov=np.diag([0.01, 0.02, 0.03, 0.04]))
    raw = ros_msgs.encode_odometry(b)
    o = deserialize_message(raw, Odometry)
    ours = ros_msgs.decode_odometry(raw)
    assert (o.pose.pose.position.x, o.pose.pose.position.y) == (1.0, 2.0)
    assert list(o.pose.covariance) == list(ours.pose.covariance)
    assert list(o.twist.covariance) == list(ours.twist.covariance)
    assert o.twist.twist.linear.x == ours.twist.twist.linear.x and o.child_frame_id == "object"

    T = planar_T(0.5, -1.0, 0.7, 0.3)
    ps = deserialize_message(sensors.encode_pose_stamped(2.0, T), PoseStamped)
    q = ps.pose.orientation
    np.testing.assert_allclose(sensors.R_from_quaternion(q.x, q.y, q.z, q.w), T[:3, :3], atol=1e-12)
    assert (ps.pose.position.x, ps.pose.position.y, ps.pose.position.z) == (0.5, -1.0, 0.3)

    pwc = deserialize_message(
        encode_pose_cdr(PoseMsg(1.0, 0.2, 0.3, 0.4, (0.1, 0.0, 0.0, 0.2, 0.0, 0.3))),
        PoseWithCovarianceStamped,
    )
    assert math.isclose(2 * math.atan2(pwc.pose.pose.orientation.z, pwc.pose.pose.orientation.w), 0.4)
    assert pwc.pose.covariance[35] == 0.3

    depth = np.array([[1.0, 0.0], [np.nan, 2.5]], dtype=np.float32)
    img = deserialize_message(sensors.encode_depth_image(4.0, depth), Image)
    assert (img.height, img.width, img.encoding, img.step) == (2, 2, "32FC1", 8)
    np.testing.assert_array_equal(np.frombuffer(bytes(img.data), "<f4").reshape(2, 2), depth)
    K = np.array([[100.0, 0.0, 1.0], [0.0, 100.0, 1.0], [0.0, 0.0, 1.0]])
    info = deserialize_message(sensors.encode_camera_info(4.0, K, 2, 2), CameraInfo)
    np.testing.assert_array_equal(np.asarray(info.k).reshape(3, 3), K)

    pts = np.array([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]])
    cloud = deserialize_message(sensors.encode_point_cloud(4.0, pts, np.array([2, 3], np.uint8)), PointCloud2)
    assert (cloud.width, cloud.point_step, [f.name for f in cloud.fields]) == (
        2,
        16,
        ["x", "y", "z", "label"],
    )


def test_rclpy_messages_decode_in_ours() -> None:
    from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped
    from sensor_msgs.msg import CameraInfo, Image

    p = PointStamped()
    p.header.stamp.sec, p.header.stamp.nanosec, p.header.frame_id = 7, 500_000_000, "world"
    p.point.x, p.point.y = 1.25, -3.0
    assert ros_msgs.decode_point_stamped(serialize_message(p)) == (7.5, 1.25, -3.0, 0.0, "world")

    ps = PoseStamped()
    ps.header.stamp.sec = 2
    ps.pose.position.x, ps.pose.orientation.z, ps.pose.orientation.w = 1.0, math.sin(0.3), math.cos(0.3)
    t, T, _ = sensors.decode_pose_stamped(serialize_message(ps))
    np.testing.assert_allclose(T, planar_T(1.0, 0.0, 0.6), atol=1e-12)

    pwc = PoseWithCovarianceStamped()
    pwc.header.stamp.sec = 1
    pwc.pose.pose.orientation.w = 1.0
    cov = np.zeros(36)
    cov[0], cov[7], cov[35] = 0.1, 0.2, 0.3
    pwc.pose.covariance = cov
    m = decode_pose(serialize_message(pwc), "application/cdr")
    assert (m.t, m.x, m.yaw, m.cov) == (1.0, 0.0, 0.0, (0.1, 0.0, 0.0, 0.2, 0.0, 0.3))

    img = Image(height=1, width=2, encoding="16UC1", step=4, data=np.array([1000, 0], "<u2").tobytes())
    img.header.stamp.sec = 3
    t, depth, _ = sensors.decode_depth_image(serialize_message(img))
    assert t == 3.0 and depth[0, 0] == pytest.approx(1.0) and depth[0, 1] == 0.0
    info = CameraInfo(height=2, width=2, k=[100.0, 0.0, 1.0, 0.0, 100.0, 1.0, 0.0, 0.0, 1.0])
    assert sensors.decode_camera_info(serialize_message(info))[2] == (2, 2)


def _loaded(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_only_the_native_node_loads_rclpy() -> None:
    code = (
        "import sys, bridge.cli, bridge.cli.ros, bridge.nodes.estimator, bridge.nodes.planner, "
        "bridge.clients, "
        "bridge.wire.codecs, bridge.tools.ros_gateway, bridge.ros.depth_sync, bridge.ros.plan_service, "
        "bridge.tools.ros_rmw_zenoh, bridge.wire.ros_plan, bridge.tools.record_bag, mua_bench.ros\n"
        "print('rclpy' in sys.modules)"
    )
    out = _loaded(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "False"


def test_a_missing_extra_is_one_line_naming_the_install() -> None:
    code = (
        "import sys; sys.modules['rclpy'] = None\n"
        "from bridge.cli import main\n"
        "sys.exit(main(['ros', '--rmw', 'dds', '--prefix', 'noextra']))"
    )
    out = _loaded(code)
    assert out.returncode != 0
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "pip install 'mua-nbv[ros]'" in lines[0], out.stderr
