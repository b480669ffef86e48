"""The ROS 2 gateway over real sessions: a ROS 2 drone through rmw_zenoh keys reaches the estimator, its
odometry goes back on rmw_zenoh's key with the attachment rmw_zenoh reads, and a ROS 2 robot's Image +
CameraInfo + camera PoseStamped become our depth frame. No ROS install: the "ROS side" is a session that
puts exactly what rmw_zenoh / zenoh-bridge-ros2dds put (the keys and attachment their code writes)."""

from __future__ import annotations

import queue
import tempfile
import threading
import time
from typing import Any

import numpy as np
from bridge_nodes import RunningNode

from bridge.net.session import ZenohSettings, open_session
from bridge.tools.ros_gateway import RosGateway
from bridge.wire import codecs, ros
from bridge.wire import ros_sensors as rs
from bridge.wire.keys import Keys
from bridge.wire.ros_keys import RosConfig, RosKeys, decode_attachment, encode_attachment, make_gid

KEYS = Keys()
K = np.array([[27.7, 0.0, 16.0], [0.0, 27.7, 11.0], [0.0, 0.0, 1.0]])  # a 32x24 camera


def _run_gateway(session: Any, config: RosConfig) -> tuple[RosGateway, threading.Event, threading.Thread]:
    gw = RosGateway(session, KEYS, config)
    gw.declare()
    stop = threading.Event()
    thread = threading.Thread(target=gw.run, args=(stop,), daemon=True)
    thread.start()
    return gw, stop, thread


def test_rmw_zenoh_drone_to_estimator_and_odometry_back(endpoint: str, estimator: RunningNode) -> None:
    config = RosConfig(mode="rmw_zenoh", domain_id=0)
    rk = RosKeys(config)
    odom_q: queue.Queue[tuple[str, bytes, bytes | None]] = queue.Queue()
    # peers do not forward for each other: the gateway is linked to both sides, as it is to a router
    gw_ep = f"unixsock-stream/{tempfile.mkdtemp(prefix='muagw')}/gw.sock"
    with (
        open_session(ZenohSettings(connect=(endpoint,), listen=(gw_ep,))) as gw_session,
        open_session(ZenohSettings(connect=(gw_ep,))) as ros_side,
    ):
        gw, stop, thread = _run_gateway(gw_session, config)
        pattern = rk.subscription(KEYS.odom("*"), ros.ODOMETRY)

        def on_odom(s: Any) -> None:
            att = s.attachment
            odom_q.put((str(s.key_expr), s.payload.to_bytes(), None if att is None else att.to_bytes()))

        sub = ros_side.declare_subscriber(pattern, on_odom)
        pos_key = rk.publication(KEYS.position("drone_1"), ros.POINT_STAMPED)
        gid = make_gid("drone")
        got: list[tuple[str, bytes, bytes | None]] = []
        deadline = time.monotonic() + 10.0
        seq = 0
        while not got and time.monotonic() < deadline:  # until every route is up
            seq += 1
            t = float(seq)
            ros_side.put(
                pos_key, ros.encode_point_stamped(t, 0.5 * t, 0.1), attachment=encode_attachment(seq, 0, gid)
            )
            try:
                got.append(odom_q.get(timeout=0.2))
            except queue.Empty:
                pass
        stop.set()
        thread.join(5.0)
        sub.undeclare()
    assert got, (
        f"no odometry back: gateway {dict(gw.counters)}, estimator {estimator.node.counters.as_dict()}"
    )
    key, payload, attachment = got[0]
    assert key.startswith("0/mua/v1/target/drone_1/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_")
    odom = ros.decode_odometry(payload)
    assert attachment is not None
    seq_out, t_ns, out_gid = decode_attachment(attachment)
    assert seq_out >= 1 and len(out_gid) == 16
    assert t_ns == odom.header.stamp.sec * 1_000_000_000 + odom.header.stamp.nanosec
    assert gw.counters["position.relayed"] >= 1 and estimator.node.counters["accepted"] >= 1


def test_ros_depth_triple_becomes_our_depth_frame(endpoint: str) -> None:
    config = RosConfig(mode="ros2dds")
    depth = np.random.default_rng(0).uniform(0.3, 2.0, (24, 32)).astype(np.float32)
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 0.3]
    frames: queue.Queue[bytes] = queue.Queue()
    settings = ZenohSettings(listen=(endpoint,))
    with open_session(settings) as gw_session, open_session(ZenohSettings(connect=(endpoint,))) as robot:
        gw, stop, thread = _run_gateway(gw_session, config)
        sub = robot.declare_subscriber(KEYS.depth("robot_a"), lambda s: frames.put(s.payload.to_bytes()))
        base = f"{KEYS.depth('robot_a')}"
        out = None
        deadline = time.monotonic() + 10.0
        t = 0.0
        while out is None and time.monotonic() < deadline:
            t += 1.0
            # as zenoh-bridge-ros2dds puts them: raw CDR, no encoding; the pose first, out of order
            robot.put(f"{base}/camera_pose", rs.encode_pose_stamped(t, T))
            robot.put(f"{base}/image", rs.encode_depth_image(t, depth, "16UC1"))
            robot.put(f"{base}/camera_info", rs.encode_camera_info(t, K, 32, 24))
            try:
                out = frames.get(timeout=0.3)
            except queue.Empty:
                pass
        robot.put(f"{base}/image", b"garbage")
        time.sleep(0.3)
        stop.set()
        thread.join(5.0)
        sub.undeclare()
    assert out is not None, "no depth frame from the ROS triple"
    frame = codecs.decode_depth(out)
    assert np.allclose(frame.depth_m, depth, atol=5e-4) and np.array_equal(frame.K, K)
    assert np.allclose(frame.T_world_cam, T)
    assert gw.counters["image.rejected.bad_cdr"] == 1
