"""``mua-nbv ros``: the ROS 2 side of our keys, for the bridge chosen by ``[ros] mode``.

In (ROS 2 -> ours):

- positions: ``geometry_msgs/PointStamped`` on the position topic of a target. With zenoh-bridge-ros2dds
  the ROS topic ``/mua/v1/target/<id>/position`` already is our key (raw CDR, no encoding: the estimator
  accepts it as it is), so only rmw_zenoh's keys are translated;
- depth: ``sensor_msgs/Image`` + ``CameraInfo`` + the camera's ``PoseStamped`` on ``.../robot/<id>/depth/
  {image, camera_info, camera_pose}``, joined by stamp into our depth frame on ``robot/<id>/depth``.

Out (ours -> ROS 2): the estimator's ``odom`` on rmw_zenoh's key, with its attachment (zenoh-bridge-
ros2dds routes our CDR key as it is). The planner service publishes the chosen view, goal and map itself.

In rmw_zenoh mode it also declares the liveliness tokens ROS 2 tools read and serves the plan as the
``nav_msgs/srv/GetPlan`` service (``bridge.tools.ros_rmw_zenoh``).

Zenoh peers do not forward for each other: run this gateway where both sides reach it, e.g. every
participant connected to rmw_zenoh's router (``zenohd``), or to the zenoh-bridge-ros2dds.
Callbacks only hand samples to the gateway's loop, which converts and publishes them.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections import Counter, OrderedDict
from typing import Any

from bridge.errors import CodecError
from bridge.net.handover import hand_over
from bridge.wire import ros as ros_msgs
from bridge.wire import ros_sensors as sensors
from bridge.wire.codecs import DEPTH_ENCODING, POSITION_CDR_ENCODING, encode_depth
from bridge.wire.keys import Keys
from bridge.wire.ros_keys import RosConfig, RosKeys, encode_attachment, make_gid

log = logging.getLogger(__name__)

_PARTS = {"image": sensors.IMAGE, "camera_info": sensors.CAMERA_INFO, "camera_pose": sensors.POSE_STAMPED}
_MAX_WAITING = 64  # depth parts kept per robot while their partners are on their way


class RosGateway:
    """Translates between our keys and a ROS 2 bridge's keys on one session; ``run(stop)`` blocks."""

    def __init__(self, session: Any, keys: Keys, config: RosConfig, node_id: str = "ros0") -> None:
        if config.mode == "off":
            raise ValueError("ros.mode is off: set [ros] mode = 'ros2dds' or 'rmw_zenoh'")
        self.session = session
        self.keys = keys
        self.config = config
        self.ros = RosKeys(config)
        self.node_id = node_id
        self.counters: Counter[str] = Counter()
        self._inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue(maxsize=10_000)
        self._parts: dict[str, OrderedDict[float, dict[str, bytes]]] = {}
        self._frames: Counter[str] = Counter()
        self._seq = 0
        self._subs: list[Any] = []

    def _hand(self, kind: str) -> Any:
        return hand_over(self._inbox, self.counters, kind)

    def declare(self) -> None:
        """Declare every subscriber (``run`` does it; tests may call it to wait for routes)."""
        k, s = self.keys, self.session
        if self.config.mode == "rmw_zenoh":
            sub = self.ros.subscription(k.position("*"), ros_msgs.POINT_STAMPED)
            self._subs.append(s.declare_subscriber(sub, self._hand("position")))
            self._subs.append(s.declare_subscriber(k.odom("*"), self._hand("odom")))
        for part, msgtype in _PARTS.items():
            key = f"{k.root}/robot/*/depth/{part}"
            self._subs.append(s.declare_subscriber(self.ros.subscription(key, msgtype), self._hand(part)))

    def run(self, stop: threading.Event) -> None:
        if not self._subs:
            self.declare()
        token = self.session.liveliness().declare_token(self.keys.alive("ros", self.node_id))
        face = None
        if self.config.mode == "rmw_zenoh":  # graph tokens and the plan service (bridge.tools.ros_rmw_zenoh)
            from bridge.tools.ros_rmw_zenoh import RmwZenohFace

            face = RmwZenohFace(self.session, self.keys, self.config, self.node_id)
            face.counters = self.counters
            face.start(stop)
        try:
            while not stop.is_set():
                try:
                    kind, key, payload = self._inbox.get(timeout=0.05)
                except queue.Empty:
                    continue
                self.handle(kind, key, payload)
        finally:
            stop.set()
            if face is not None:
                face.close()
            token.undeclare()
            for sub in self._subs:
                sub.undeclare()
            self._subs.clear()

    def handle(self, kind: str, key: str, payload: bytes) -> None:
        """One sample; a bad one is a counted, logged rejection (nothing published)."""
        try:
            if kind == "position":
                ros_msgs.decode_point_stamped(payload)
                self.session.put(self.ros.our_key(key), payload, encoding=POSITION_CDR_ENCODING)
            elif kind == "odom":
                self._odom(key, payload)
            else:
                self._depth_part(kind, key, payload)
            self.counters[f"{kind}.relayed"] += 1
        except CodecError as exc:
            self.counters[f"{kind}.rejected.{exc.reason}"] += 1
            log.warning("ros gateway: rejected %s on %s: %s", kind, key, exc)

    def _odom(self, key: str, payload: bytes) -> None:
        msg = ros_msgs.decode_odometry(payload)
        t_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        ros_key = self.ros.publication(key, ros_msgs.ODOMETRY)
        self._seq += 1
        attachment = encode_attachment(self._seq, t_ns, make_gid(self.node_id, ros_key))
        self.session.put(ros_key, payload, attachment=attachment)

    def _depth_part(self, part: str, key: str, payload: bytes) -> None:
        ours = self.ros.our_key(key)
        depth_key = ours.rsplit("/", 1)[0]
        robot_id = self.keys.parse_robot(depth_key)
        msg = ros_msgs._deserialize(payload, _PARTS[part])
        t = ros_msgs.seconds_from_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec)
        waiting = self._parts.setdefault(robot_id, OrderedDict())
        got = waiting.setdefault(t, {})
        got[part] = payload
        while len(waiting) > _MAX_WAITING:
            waiting.popitem(last=False)
            self.counters["depth.incomplete_dropped"] += 1
        if len(got) < len(_PARTS):
            return
        del waiting[t]
        frame = sensors.depth_frame_from_ros(
            got["image"], got["camera_info"], got["camera_pose"], self._frames[robot_id]
        )
        self._frames[robot_id] += 1
        self.session.put(depth_key, encode_depth(frame), encoding=DEPTH_ENCODING)
        self.counters["depth.frames"] += 1
