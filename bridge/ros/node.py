"""The native ROS 2 node: one rclpy node on the user's graph (any RMW; Fast DDS from the wheels) and one
Zenoh session with our services, translating both ways with the mapping of ``bridge.wire.ros*``.

ROS topics are our keys with a leading ``/`` (``bridge.wire.ros_keys.topic_of_key``), the same names
zenoh-bridge-ros2dds gives them, so both deployments look alike (``--ros-args -r`` remaps as usual):

- in, best-effort, depth ``sensor_depth``: ``/mua/v1/target/<id>/position`` ``PointStamped`` and
  ``.../pose`` ``PoseWithCovarianceStamped`` (checked by our decoders, put on our keys as CDR);
  ``/mua/v1/robot/<id>/depth/{image,camera_info,camera_pose}`` (joined by ``DepthSync``, sent to the
  planner service as our depth frames);
- out, reliable: ``.../target/<id>/odom`` ``Odometry`` (the estimator's own CDR bytes, published raw),
  ``.../robot/<id>/{view,goal}`` ``PoseStamped``, ``.../robot/<id>/map`` ``PointCloud2`` (transient
  local), ``.../robot/<id>/plan/markers`` ``MarkerArray``, ``.../robot/<id>/plan/status`` ``String``,
  ``.../robot/<id>/fusion`` ``String`` (the planner's JSON outcome of each depth frame: fused, or why not);
- service ``/mua/v1/robot/<id>/plan`` ``nav_msgs/srv/GetPlan`` (``bridge.ros.plan_service``).

Threads: the rclpy executor spins in its own thread; its callbacks only hand bytes to a queue. The
caller's thread runs ``run(stop)``, the loop that decodes and forwards; a second loop owned by the node
handles depth frames and plans in arrival order (a plan takes seconds and must not hold up beliefs). A
service callback waits for its plan at most ``plan_timeout_s + 6`` s (the query, and up to 5 s of finding
the planner first), then answers "timeout" itself.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from bridge.errors import BridgeError, CodecError
from bridge.net.handover import hand_over
from bridge.ros import load_rclpy, plan_service
from bridge.ros import markers as ros_markers
from bridge.ros.depth_sync import PARTS, DepthSync
from bridge.ros.params import declare_config
from bridge.ros.plan_view import PlanView
from bridge.wire.codecs import POSITION_CDR_ENCODING, decode_position
from bridge.wire.keys import Keys
from bridge.wire.pose import POSE_CDR_ENCODING, decode_pose
from bridge.wire.ros_keys import RosConfig, topic_of_key

log = logging.getLogger(__name__)

NODE = "ros"
_INBOX = 10_000
_STATUS_PERIOD_S = 0.5
_SERVICE_MARGIN_S = 6.0  # the planner port looks for its planner (<= 5 s) before the query


@dataclass
class _PlanJob:
    robot_id: str
    request: Any
    done: threading.Event = field(default_factory=threading.Event)
    path: Any = None
    abandoned: bool = False  # the service answered "timeout" already: a late result says nothing more


def _qos(rclpy: Any, sensor: bool, depth: int, latched: bool = False) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if sensor else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class NativeRosNode:
    """rclpy node + our Zenoh session; ``run(stop)`` blocks until ``stop`` is set, then cleans up."""

    def __init__(
        self,
        session: Any,
        keys: Keys,
        table: RosConfig,
        node_id: str = "ros0",
        ros_args: list[str] | None = None,
        view: PlanView | None = None,
    ) -> None:
        rclpy = load_rclpy()
        from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
        from rclpy.executors import MultiThreadedExecutor

        self.session, self.keys, self.node_id = session, keys, node_id
        self.counters: Counter[str] = Counter()
        self._inbox: queue.Queue[tuple[str, str, Any]] = queue.Queue(maxsize=_INBOX)
        self._robot_inbox: queue.Queue[tuple[str, str, Any]] = queue.Queue(maxsize=_INBOX)
        self._context = rclpy.Context()
        rclpy.init(args=["mua-nbv-ros", *(ros_args or [])], context=self._context)
        self.node = rclpy.create_node(f"mua_nbv_{node_id}", context=self._context)
        self.cfg = declare_config(self.node, table)
        self._sync = DepthSync(self.cfg.sync_tolerance_s, self.cfg.sync_window_s, self.counters)
        self._subs_group = ReentrantCallbackGroup()
        self._pubs: dict[str, Any] = {}
        self._zsubs: list[Any] = []
        self._ports: dict[str, Any] = {}
        self._cameras: dict[str, Any] = {}
        self._iteration: Counter[str] = Counter()
        self._view = view if view is not None else PlanView()
        self._map_of_key = {f"{keys.root}/robot/{rid}/map": rid for rid in self.cfg.robots}
        self._declare_ros(rclpy, MutuallyExclusiveCallbackGroup)
        self._executor = MultiThreadedExecutor(num_threads=2 + len(self.cfg.robots), context=self._context)
        self._executor.add_node(self.node)

    # ------------------------------------------------------------------------------------------ ROS side
    def _hand(self, kind: str, ident: str, box: queue.Queue[tuple[str, str, Any]]) -> Any:
        def on_message(data: bytes) -> None:  # executor thread: hand over only
            try:
                box.put_nowait((kind, ident, data))
            except queue.Full:
                self.counters["dropped_overflow"] += 1

        return on_message

    def _declare_ros(self, rclpy: Any, exclusive_group: Any) -> None:
        from geometry_msgs.msg import PointStamped, PoseStamped, PoseWithCovarianceStamped
        from nav_msgs.msg import Odometry
        from nav_msgs.srv import GetPlan
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2
        from std_msgs.msg import String
        from visualization_msgs.msg import MarkerArray

        cfg, k, n = self.cfg, self.keys, self.node
        sensor = _qos(rclpy, True, cfg.sensor_depth)
        # Fast DDS loses best-effort samples over its 512 kB shared-memory segment (1 of 30 VGA 32FC1
        # images arrived, measured); a reliable reader keeps them but matches only reliable publishers.
        depth_qos = _qos(rclpy, not cfg.depth_reliable, cfg.sensor_depth)
        reliable, latched = _qos(rclpy, False, 10), _qos(rclpy, False, 1, latched=True)

        def sub(msgtype: Any, key: str, kind: str, ident: str, box: Any, qos: Any = sensor) -> None:
            n.create_subscription(
                msgtype,
                topic_of_key(key),
                self._hand(kind, ident, box),
                qos,
                callback_group=self._subs_group,
                raw=True,
            )

        for tid in cfg.targets:
            sub(PointStamped, k.position(tid), "position", tid, self._inbox)
            sub(PoseWithCovarianceStamped, k.pose(tid), "pose", tid, self._inbox)
            self._pubs[k.odom(tid)] = n.create_publisher(Odometry, topic_of_key(k.odom(tid)), reliable)
        for rid in cfg.robots:
            root = f"{k.root}/robot/{rid}"
            for part, msgtype in zip(PARTS, (Image, CameraInfo, PoseStamped), strict=True):
                sub(msgtype, f"{root}/depth/{part}", part, rid, self._robot_inbox, depth_qos)
            for leaf, msgtype, qos in (
                ("view", PoseStamped, reliable),
                ("goal", PoseStamped, reliable),
                ("map", PointCloud2, latched),
                ("plan/markers", MarkerArray, reliable),
                ("plan/status", String, latched),
                ("fusion", String, reliable),
            ):
                self._pubs[f"{root}/{leaf}"] = n.create_publisher(
                    msgtype, topic_of_key(f"{root}/{leaf}"), qos
                )
            n.create_service(
                GetPlan, topic_of_key(k.plan(rid)), self._service(rid), callback_group=exclusive_group()
            )

    def _service(self, robot_id: str) -> Any:
        def on_call(request: Any, response: Any) -> Any:  # executor thread: hand over, wait bounded
            job = _PlanJob(robot_id, request)
            try:
                self._robot_inbox.put_nowait(("plan", robot_id, job))
            except queue.Full:
                self.counters["plan.overflow"] += 1
            if job.done.wait(self.cfg.plan_timeout_s + _SERVICE_MARGIN_S) and job.path is not None:
                response.plan = job.path
                return response
            job.abandoned = True
            self.counters["plan.service_timeout"] += 1
            t_exec = plan_service.stamp_s(request.goal.header)
            self._status(robot_id, plan_service.status_json(-1, t_exec, None, "no answer within the timeout"))
            response.plan = plan_service.empty_path(t_exec)
            return response

        return on_call

    # ------------------------------------------------------------------------------------------ Zenoh side
    def _on_zenoh(self, kind: str) -> Any:
        return hand_over(self._inbox, self.counters, kind)

    def _declare_zenoh(self) -> None:
        from bridge.clients import ZenohPlannerPort

        k, s = self.keys, self.session
        for tid in self.cfg.targets:
            self._zsubs.append(s.declare_subscriber(k.odom(tid), self._on_zenoh("out")))
        for rid in self.cfg.robots:
            for leaf in ("view", "goal", "map"):
                self._zsubs.append(
                    s.declare_subscriber(f"{k.root}/robot/{rid}/{leaf}", self._on_zenoh("out"))
                )
            self._zsubs.append(s.declare_subscriber(k.fusion(rid), self._on_zenoh("fusion")))
            self._ports[rid] = ZenohPlannerPort(
                s,
                k,
                rid,
                timeout_s=self.cfg.plan_timeout_s,
                retries=0,
                outcome_timeout_s=0.0,
                match_timeout_s=1.0,
            )
        self._token = s.liveliness().declare_token(k.alive(NODE, self.node_id))
        self._status_pub = s.declare_publisher(k.status(NODE, self.node_id), encoding="application/json")

    # ------------------------------------------------------------------------------------------ loops
    def run(self, stop: threading.Event) -> None:
        """Spin rclpy in its thread, the robot loop in another, the forwarding loop here."""
        self._declare_zenoh()
        spinner = threading.Thread(target=self._executor.spin, name="rclpy-spin", daemon=True)
        robots = threading.Thread(target=self._robot_loop, args=(stop,), name="ros-robots", daemon=True)
        spinner.start()
        robots.start()
        next_status = 0.0
        try:
            while not stop.is_set():
                if time.monotonic() >= next_status:
                    next_status = time.monotonic() + _STATUS_PERIOD_S
                    self._status_pub.put(
                        json.dumps({"node_id": self.node_id, "counters": dict(self.counters)})
                    )
                try:
                    kind, ident, data = self._inbox.get(timeout=0.05)
                except queue.Empty:
                    continue
                self._guard(self._forward, kind, ident, data)
        finally:
            stop.set()
            robots.join(self.cfg.plan_timeout_s + _SERVICE_MARGIN_S)
            self.close()

    def _guard(self, fn: Any, kind: str, ident: str, data: Any) -> None:
        try:
            fn(kind, ident, data)
        except CodecError as exc:
            self.counters[f"{kind}.rejected.{exc.reason}"] += 1
            log.warning("ros node: rejected %s of %s: %s", kind, ident, exc)

    def _forward(self, kind: str, ident: str, data: bytes) -> None:
        if kind == "position":
            decode_position(data, POSITION_CDR_ENCODING)  # NaN, bad CDR, ...: refused here, counted
            self.session.put(self.keys.position(ident), data, encoding=POSITION_CDR_ENCODING)
        elif kind == "pose":
            decode_pose(data, POSE_CDR_ENCODING)
            self.session.put(self.keys.pose(ident), data, encoding=POSE_CDR_ENCODING)
        elif kind == "out":
            self._pubs[ident].publish(data)  # our CDR is the ROS message: published raw, not re-encoded
            if ident in self._map_of_key:
                self._view.keep_map(self._map_of_key[ident], data)  # the proxy markers are fitted to it
        elif kind == "fusion":
            from std_msgs.msg import String

            self._pubs[ident].publish(String(data=data.decode("utf-8", "replace")))  # our JSON, as is
        self.counters[f"{kind}.relayed"] += 1

    def _robot_loop(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                kind, rid, data = self._robot_inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            if kind == "plan":
                self._plan(data)
            elif kind == "image" and len(data) > self.cfg.max_image_bytes:
                self.counters["image.rejected.too_large"] += 1
                log.warning("ros node: image of robot %s has %d bytes, over max_image_bytes", rid, len(data))
            else:
                self._guard(self._depth, kind, rid, data)

    def _depth(self, part: str, robot_id: str, data: bytes) -> None:
        if part == "camera_info":
            from bridge.wire.ros_sensors import decode_camera_info

            _, K, (h, w), _ = decode_camera_info(data)
            self._cameras[robot_id] = (K, (w, h))
        frame = self._sync.add(robot_id, part, data)
        if frame is not None:
            self._ports[robot_id].integrate(frame)
            self.counters["depth.frames"] += 1

    def _plan(self, job: _PlanJob) -> None:
        rid = job.robot_id
        self._iteration[rid] += 1  # plans are numbered 1, 2, ... as an episode's (0 is its first view)
        iteration = self._iteration[rid]
        t_exec = plan_service.stamp_s(job.request.goal.header)
        try:
            req = plan_service.plan_request_from_ros(job.request, iteration, self.cfg)
            t_exec = req.t_exec_s
            result = self._ports[rid].plan(req)
        except (
            BridgeError,
            ValueError,
        ) as exc:  # refused, timed out or a bad request: an answer all the same
            self.counters["plan.failed"] += 1
            log.warning("ros node: plan %d of robot %s failed: %s", iteration, rid, exc)
            why = f"{type(exc).__name__}: {exc}"
            self._status(rid, plan_service.status_json(iteration, t_exec, None, why), job)
            job.path = plan_service.empty_path(t_exec)
            job.done.set()
            return
        self.counters["plan.answered"] += 1
        self._status(rid, plan_service.status_json(iteration, t_exec, result), job)
        job.path = plan_service.path_of_result(result, t_exec)
        job.done.set()
        extra = self._view.markers(self.session, self.keys, self._target_of(rid), rid, req, result)
        self._pubs[f"{self.keys.root}/robot/{rid}/plan/markers"].publish(
            ros_markers.plan_markers(result, t_exec, self._cameras.get(rid), extra=extra)
        )

    def _target_of(self, robot_id: str) -> str | None:
        """The target a robot's plans are about, as the planner takes it: the robot's own id when it is a
        target here, else the only target (None when there are several)."""
        if robot_id in self.cfg.targets:
            return robot_id
        return self.cfg.targets[0] if len(self.cfg.targets) == 1 else None

    def _status(self, robot_id: str, text: str, job: _PlanJob | None = None) -> None:
        from std_msgs.msg import String

        if job is not None and job.abandoned:
            return
        self._pubs[f"{self.keys.root}/robot/{robot_id}/plan/status"].publish(String(data=text))

    def close(self) -> None:
        """Undeclare Zenoh entities first (an interpreter with callbacks declared hangs at exit)."""
        for sub in self._zsubs:
            sub.undeclare()
        self._zsubs.clear()
        for port in self._ports.values():
            port.close()
        self._ports.clear()
        if getattr(self, "_token", None) is not None:
            self._token.undeclare()
            self._status_pub.undeclare()
            self._token = None
        self._executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        if self._context.ok():
            self._context.shutdown()
