"""The native ROS 2 node on a live ROS 2 graph (rclpy over Fast DDS, a ROS_DOMAIN_ID of this run only),
between real estimator and planner processes and rclpy participants of the test: a drone's PointStamped
fixes at 10 Hz come back as the estimator's Odometry (equal to the beliefs on our keys), a robot's depth
triples rendered by the simulator are fused, a GetPlan call returns the view a Zenoh plan query returns
for the same inputs, and bad input from the ROS side is counted and logged, the node running on."""

from __future__ import annotations

import json
import math
import queue
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ros extra: pip install 'mua-nbv[ros]'")

from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from nav_msgs.srv import GetPlan  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from ros_graph import RosSide, drain  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from bridge.clients import ZenohPlannerPort  # noqa: E402
from bridge.wire.beliefs import decode_belief  # noqa: E402
from bridge.wire.ros import decode_odometry  # noqa: E402
from bridge.wire.ros_sensors import R_from_quaternion, depth_frame_to_ros  # noqa: E402
from mapping.frame import DepthFrame  # noqa: E402
from mapping.geometry import planar_T  # noqa: E402
from planner import PlanRequest  # noqa: E402
from planner.request import plan_seed  # noqa: E402

pytestmark = [pytest.mark.system, pytest.mark.slow, pytest.mark.timeout(240)]
HERE = Path(__file__).parent
ID = "rosep"


@pytest.fixture
def ros_domain(monkeypatch: pytest.MonkeyPatch) -> int:
    """A domain of this run only (children inherit it), so parallel runs never see each other."""
    domain = 1 + uuid.uuid4().int % 200
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    return domain


def _render(t_s: float, object_xy: tuple[float, float]) -> tuple[DepthFrame, tuple[float, float, float]]:
    from sim.meshes import load_target
    from sim.world import World

    robot = (object_xy[0], object_xy[1] - 1.2, math.pi / 2)
    with World(load_target("bunny", 0.9)) as world:
        world.set_object_pose(object_xy[0], object_xy[1], 0.0)
        world.set_robot_pose(*robot)
        T = world.T_world_cam()
        depth = world.render_depth(T)
        K = world.camera.K
    return DepthFrame(t_s=t_s, depth_m=depth, K=K, T_world_cam=T), robot


def _stamp(msg: object) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9  # type: ignore[attr-defined]


def _T_of(pose: object) -> np.ndarray:
    p, o = pose.position, pose.orientation  # type: ignore[attr-defined]
    T = np.eye(4)
    T[:3, :3] = R_from_quaternion(o.x, o.y, o.z, o.w)
    T[:3, 3] = [p.x, p.y, p.z]
    return T


def _config(tmp_path: Path) -> Path:
    cfg = tmp_path / "ros.toml"
    cfg.write_text(
        f'[ros]\ntargets = ["{ID}"]\nrobots = ["{ID}"]\nmax_image_bytes = 400000\nsync_window_s = 0.5\n'
        "plan_timeout_s = 30.0\nplan_limits = [1.0, 1.6]\n"
    )
    return cfg


def test_native_node_on_a_live_graph(services, probe_factory, tmp_path: Path, ros_domain: int) -> None:
    e_ep = services.start_service("estimator", "estimator", "--node-id", "e0").endpoints[0]
    p_ep = services.start_service(
        "planner", "planner", "--connect", e_ep, "--node-id", "p0", "--config", str(HERE / "fast.toml")
    ).endpoints[0]
    r_ep = services.start_service(
        "ros", "ros", "--rmw", "dds", "--connect", e_ep, "--connect", p_ep, "--config", str(_config(tmp_path))
    ).endpoints[0]
    probe = probe_factory([e_ep, p_ep, r_ep])
    root = f"/{probe.keys.root}"
    zodom: queue.Queue[bytes] = queue.Queue()
    zbelief: queue.Queue[bytes] = queue.Queue()
    zfusion: queue.Queue[bytes] = queue.Queue()
    subs = [
        probe.session.declare_subscriber(probe.keys.odom(ID), lambda s: zodom.put(s.payload.to_bytes())),
        probe.session.declare_subscriber(probe.keys.belief(ID), lambda s: zbelief.put(s.payload.to_bytes())),
        probe.session.declare_subscriber(probe.keys.fusion(ID), lambda s: zfusion.put(s.payload.to_bytes())),
    ]
    side = RosSide("drone_and_robot")
    try:
        position_pub = _positions_and_beliefs(side, root, zodom, zbelief)
        _graph_lists_our_topics(side, root)
        pubs = {**_depth_and_plan(side, probe, root, zfusion), "position": position_pub}
        _bad_input_is_counted(side, probe, root, pubs)
    finally:
        for s in subs:
            s.undeclare()
        side.close()


def _positions_and_beliefs(side: RosSide, root: str, zodom: queue.Queue, zbelief: queue.Queue) -> object:
    pub = side.publisher(PointStamped, f"{root}/target/{ID}/position")
    odom = side.collect(Odometry, f"{root}/target/{ID}/odom")
    assert side.wait_matched(pub), "the node's position subscription never matched"
    assert side.wait_publisher(f"{root}/target/{ID}/odom"), "the node's Odometry publisher never appeared"
    # The estimator's first update of a new target is slow (its smoother warms up) and coalesces the
    # fixes queued meanwhile: one warm-up fix, answered, before the 10 Hz stream that is compared.
    warm = PointStamped()
    warm.header.frame_id = "world"
    assert any(pub.publish(warm) or drain(odom, 1, 3.0) for _ in range(5)), "no Odometry for the warm-up"
    drain(zodom, 1, 2.0)
    drain(zbelief, 1, 2.0)
    n = 20
    for i in range(1, n + 1):  # a drone at 10 Hz, 0.5 m/s along x
        msg = PointStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * 100_000_000, 1_000_000_000)
        msg.header.frame_id = "world"
        msg.point.x, msg.point.y = 0.05 * i, 0.0
        pub.publish(msg)
        time.sleep(0.1)
    got = drain(odom, n, 20.0)
    zenoh_odom = {round(_stamp(m := decode_odometry(b)), 6): m for b in drain(zodom, n, 5.0)}
    # best-effort in: 2 may drop; what the estimator published on our key all came back over ROS 2
    assert len(got) >= n - 2 and len(got) == len(zenoh_odom), (
        f"{len(got)} of {n} Odometry back, {len(zenoh_odom)} on our key"
    )
    beliefs = {round(m.current.t, 6): m.current for m in map(decode_belief, drain(zbelief, n, 5.0))}
    for raw in got:
        ros = deserialize_message(raw, Odometry)
        t = round(_stamp(ros), 6)
        ours = zenoh_odom[t]
        assert ros.pose.pose.position.x == ours.pose.pose.position.x
        assert ros.pose.pose.position.y == ours.pose.pose.position.y
        assert list(ros.pose.covariance) == list(ours.pose.covariance)
        assert list(ros.twist.covariance) == list(ours.twist.covariance)
        assert ros.child_frame_id == ours.child_frame_id
        b = beliefs[t]
        assert (ros.pose.pose.position.x, ros.pose.pose.position.y) == (float(b.mean[0]), float(b.mean[1]))
    return pub


def _graph_lists_our_topics(side: RosSide, root: str) -> None:
    want = {
        f"{root}/target/{ID}/position": "geometry_msgs/msg/PointStamped",
        f"{root}/target/{ID}/pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
        f"{root}/target/{ID}/odom": "nav_msgs/msg/Odometry",
        f"{root}/robot/{ID}/depth/image": "sensor_msgs/msg/Image",
        f"{root}/robot/{ID}/depth/camera_info": "sensor_msgs/msg/CameraInfo",
        f"{root}/robot/{ID}/depth/camera_pose": "geometry_msgs/msg/PoseStamped",
        f"{root}/robot/{ID}/view": "geometry_msgs/msg/PoseStamped",
        f"{root}/robot/{ID}/goal": "geometry_msgs/msg/PoseStamped",
        f"{root}/robot/{ID}/map": "sensor_msgs/msg/PointCloud2",
        f"{root}/robot/{ID}/plan/markers": "visualization_msgs/msg/MarkerArray",
        f"{root}/robot/{ID}/plan/status": "std_msgs/msg/String",
        f"{root}/robot/{ID}/fusion": "std_msgs/msg/String",
    }
    topics = side.topics()
    for name, msgtype in want.items():
        assert topics.get(name) == [msgtype], f"{name}: {topics.get(name)}"
    services = dict(side.node.get_service_names_and_types())
    assert services.get(f"{root}/robot/{ID}/plan") == ["nav_msgs/srv/GetPlan"]


def _publish_triple(side: RosSide, pubs: dict, frame: DepthFrame) -> None:
    image, info, pose = depth_frame_to_ros(frame)
    # as a ROS robot would: typed messages (ours decoded by rclpy, published by rclpy)
    for part, payload, msgtype in (
        ("image", image, Image),
        ("camera_info", info, CameraInfo),
        ("camera_pose", pose, PoseStamped),
    ):
        pubs[part].publish(deserialize_message(payload, msgtype))


def _depth_and_plan(side: RosSide, probe, root: str, zfusion: queue.Queue) -> dict:  # type: ignore[no-untyped-def]
    pubs = {
        part: side.publisher(t, f"{root}/robot/{ID}/depth/{part}")
        for part, t in (("image", Image), ("camera_info", CameraInfo), ("camera_pose", PoseStamped))
    }
    views = side.collect(PoseStamped, f"{root}/robot/{ID}/view")
    status = side.collect(String, f"{root}/robot/{ID}/plan/status")
    for p in pubs.values():
        assert side.wait_matched(p)
    t_s = 1.9
    frame, robot = _render(t_s, (0.05 * 19, 0.0))
    assert np.count_nonzero(frame.depth_m) > 100, "the simulator rendered no object"
    fused = []
    for _ in range(3):  # best-effort: a lost part is sent again (bounded)
        _publish_triple(side, pubs, frame)
        fused = drain(zfusion, 1, 5.0)
        if fused:
            break
    assert fused, "no fusion outcome of the robot's depth triple"
    assert json.loads(fused[0]).get("dropped") is None, fused[0]

    req = GetPlan.Request()
    req.start = PoseStamped()
    req.start.header.stamp.sec, req.start.header.stamp.nanosec = 1, 900_000_000
    req.start.header.frame_id = "world"
    req.start.pose.position.x, req.start.pose.position.y = robot[0], robot[1]
    req.start.pose.orientation.z, req.start.pose.orientation.w = (
        math.sin(robot[2] / 2),
        math.cos(robot[2] / 2),
    )
    req.goal.header.stamp.sec, req.goal.header.stamp.nanosec = 2, 900_000_000
    resp = side.call(GetPlan, f"{root}/robot/{ID}/plan", req, timeout_s=40.0)
    assert resp is not None, "GetPlan call unanswered"
    assert len(resp.plan.poses) == 2, f"empty path; status: {drain(status, 1, 2.0)}"
    st = json.loads(deserialize_message(drain(status, 1, 5.0)[0], String).data)
    assert st["ok"] and st["iteration"] == 1

    # The same question over Zenoh (same time, pose, limits, seed, iteration): the same answer.
    port = ZenohPlannerPort(probe.session, probe.keys, ID, 30.0, 0, outcome_timeout_s=0.0)
    ours = port.plan(
        PlanRequest(
            t_s=t_s, dt_s=1.0, robot_pose=robot, limits=(1.0, 1.6), rng_seed=plan_seed(0, 1), iteration=1
        )
    )
    port.close()
    assert st["degraded"] == bool(ours.degraded) and st["reason"] == str(ours.degraded_reason)
    x, y, yaw = ours.best.base_pose
    np.testing.assert_allclose(_T_of(resp.plan.poses[0].pose), planar_T(x, y, yaw), atol=1e-9)
    np.testing.assert_allclose(_T_of(resp.plan.poses[1].pose), ours.best.T_world_cam, atol=1e-9)
    view = [deserialize_message(v, PoseStamped) for v in drain(views, 2, 10.0)]
    assert view, "no view PoseStamped over ROS 2"
    np.testing.assert_allclose(_T_of(view[0].pose), ours.best.T_world_cam, atol=1e-9)
    assert abs(_stamp(view[0]) - (t_s + 1.0)) < 1e-6
    return pubs


def _bad_input_is_counted(side: RosSide, probe, root: str, pubs: dict) -> None:  # type: ignore[no-untyped-def]
    # the publishers already matched both ways (their samples reached the node): best-effort loses little
    pos, img, info = pubs["position"], pubs["image"], pubs["camera_info"]
    pose_pub = side.publisher(PoseWithCovarianceStamped, f"{root}/target/{ID}/pose")
    want = {
        "position.rejected.non_finite": 1,
        "image.rejected.bad_encoding": 1,
        "image.rejected.too_large": 1,
        "depth.unmatched": 1,
        "pose.relayed": 1,  # and a good map pose goes through to the estimator's pose key
    }

    def bad_round() -> None:
        nan = PointStamped()
        nan.header.stamp.sec = 3
        nan.point.x = float("nan")
        pos.publish(nan)
        pose = PoseWithCovarianceStamped()
        pose.header.stamp.sec, pose.header.frame_id = 2, "world"
        pose.pose.pose.orientation.w = 1.0
        pose.pose.covariance[0] = pose.pose.covariance[7] = pose.pose.covariance[35] = 0.01
        pose_pub.publish(pose)
        rgb = Image(height=4, width=4, encoding="rgb8", step=12, data=bytes(48))
        rgb.header.stamp.sec = 4
        img.publish(rgb)
        time.sleep(0.1)
        huge = Image(height=330, width=330, encoding="32FC1", step=1320, data=bytes(330 * 330 * 4))
        img.publish(huge)  # 436 kB, over max_image_bytes (and under Fast DDS's 512 kB shared memory segment)
        time.sleep(0.1)
        lone = CameraInfo(height=4, width=4, k=[1.0, 0.0, 2.0, 0.0, 1.0, 2.0, 0.0, 0.0, 1.0])
        lone.header.stamp.sec = 5  # no image or pose with this stamp ever comes
        info.publish(lone)
        later = CameraInfo(height=4, width=4, k=[1.0, 0.0, 2.0, 0.0, 1.0, 2.0, 0.0, 0.0, 1.0])
        later.header.stamp.sec = 7  # a second later: the lone one is past the window
        info.publish(later)

    for _ in range(5):  # best-effort: bounded repeats until every kind has been counted
        bad_round()
        try:
            st = probe.status(
                "ros",
                "ros0",
                timeout_s=5.0,
                until=lambda s: all(s["counters"].get(k, 0) >= v for k, v in want.items()),
            )
            break
        except AssertionError:
            st = None
    assert st is not None, json.dumps(probe.status("ros", "ros0"))
    assert st["counters"]["position.relayed"] >= 18  # and the node kept going


def test_a_plan_with_no_planner_is_an_answer_not_a_hang(services, tmp_path: Path, ros_domain: int) -> None:
    e_ep = services.start_service("estimator", "estimator", "--node-id", "e0").endpoints[0]
    cfg = tmp_path / "ros.toml"
    cfg.write_text(f'[ros]\ntargets = ["{ID}"]\nrobots = ["{ID}"]\nplan_timeout_s = 2.0\n')
    services.start_service("ros", "ros", "--rmw", "dds", "--connect", e_ep, "--config", str(cfg))
    side = RosSide("lonely_robot")
    try:
        status = side.collect(String, f"/{services.prefix}/v1/robot/{ID}/plan/status")
        req = GetPlan.Request()
        req.start.header.stamp.sec = 1
        req.start.pose.orientation.w = 1.0
        t0 = time.monotonic()
        resp = side.call(GetPlan, f"/{services.prefix}/v1/robot/{ID}/plan", req, timeout_s=30.0)
        assert resp is not None, "no answer at all"
        assert time.monotonic() - t0 < 30.0 and resp.plan.poses == []
        st = json.loads(deserialize_message(drain(status, 1, 5.0)[0], String).data)
        # the port's own timeout, or the service's bound when finding no planner took longer: both answers
        assert not st["ok"] and st["degraded"], st
        assert "PlanTimeoutError" in st["reason"] or "no answer within" in st["reason"], st
    finally:
        side.close()
