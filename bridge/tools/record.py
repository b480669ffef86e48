"""``mua-nbv record``: the project's keys written as ROS 2 channels of one MCAP file (Foxglove, ``ros2 bag``).

Every channel is a ROS 2 topic (our key with a leading ``/``) with its ``ros2msg`` schema and CDR
messages; the log time is the wall time of arrival (ns), the publish time the message's own stamp.

| our key | channel(s) | type |
|---|---|---|
| ``target/{id}/position`` (JSON or CDR) | ``.../position`` | ``geometry_msgs/msg/PointStamped`` |
| ``target/{id}/belief`` (JSON) | ``.../belief`` | ``std_msgs/msg/String`` (the JSON, exact) |
| ``target/{id}/odom`` | ``.../odom`` | ``nav_msgs/msg/Odometry`` |
| ``target/{id}/pose`` (CDR or JSON) | ``.../pose`` | ``PoseWithCovarianceStamped`` or ``String`` |
| ``robot/{id}/depth`` | ``depth/{image,camera_info,camera_pose}`` | Image, CameraInfo, PoseStamped |
| ``robot/{id}/view``, ``.../goal`` | same | ``geometry_msgs/msg/PoseStamped`` |
| ``robot/{id}/map`` | same | ``sensor_msgs/msg/PointCloud2`` |
| ``robot/{id}/plan/log`` (JSON) | same | ``std_msgs/msg/String`` |

Status and liveliness keys are not recorded. Zenoh callbacks only queue the samples; the writer runs
in the recorder's own thread. A sample that cannot be converted is counted and skipped.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.errors import CodecError
from bridge.wire import ros as ros_msgs
from bridge.wire import ros_sensors as sensors
from bridge.wire.keys import Keys

log = logging.getLogger(__name__)

STRING = "std_msgs/msg/String"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"
_ROBOT_CDR = {"view": sensors.POSE_STAMPED, "goal": sensors.POSE_STAMPED, "map": sensors.POINT_CLOUD2}


def encode_string(text: str) -> bytes:
    """CDR ``std_msgs/msg/String``."""
    ts = ros_msgs.typestore()
    return bytes(ts.serialize_cdr(ts.types[STRING](data=text), STRING))


def decode_string(payload: bytes) -> str:
    return str(ros_msgs._deserialize(bytes(payload), STRING).data)


def convert(keys: Keys, key: str, payload: bytes, encoding: str) -> list[tuple[str, str, bytes]]:
    """``[(topic, msgtype, cdr)]`` for one sample of ours ([] for keys that are not recorded)."""
    from bridge.wire import codecs

    root = keys.root + "/"
    if not key.startswith(root):
        return []
    rest = key[len(root) :]
    kind, _, tail = rest.partition("/")
    _ident, _, leaf = tail.partition("/")
    topic = "/" + key
    cdr = encoding.startswith("application/cdr")
    if kind == "target":
        if leaf == "position":
            m = codecs.decode_position(payload, encoding)
            return [(topic, ros_msgs.POINT_STAMPED, ros_msgs.encode_point_stamped(m.t, m.x, m.y, m.frame))]
        if leaf == "belief":
            codecs.decode_belief(payload)  # only valid beliefs are recorded
            return [(topic, STRING, encode_string(payload.decode()))]
        if leaf == "odom":
            ros_msgs.decode_odometry(payload)
            return [(topic, ros_msgs.ODOMETRY, payload)]
        if leaf == "pose":
            return [(topic, POSE_COV, payload) if cdr else (topic, STRING, encode_string(payload.decode()))]
    elif kind == "robot":
        if leaf == "depth":
            image, info, pose = sensors.depth_frame_to_ros(codecs.decode_depth(payload))
            return [
                (f"{topic}/image", sensors.IMAGE, image),
                (f"{topic}/camera_info", sensors.CAMERA_INFO, info),
                (f"{topic}/camera_pose", sensors.POSE_STAMPED, pose),
            ]
        if leaf in _ROBOT_CDR:
            return [(topic, _ROBOT_CDR[leaf], payload)]
        if leaf == "plan/log":
            return [(topic, STRING, encode_string(payload.decode()))]
    return []


@dataclass
class RecordStats:
    written: Counter[str] = field(default_factory=Counter)
    skipped: Counter[str] = field(default_factory=Counter)


class McapRecorder:
    """Writes ROS 2 channels to one ``.mcap`` file (zstd chunks), schemas from the rosbags typestore."""

    def __init__(self, path: str | Path) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # closed in close()
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="mua-nbv")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}

    def _channel(self, topic: str, msgtype: str) -> int:
        if topic not in self._channels:
            if msgtype not in self._schemas:
                text = ros_msgs.typestore().generate_msgdef(msgtype, ros_version=2)[0]
                self._schemas[msgtype] = self._writer.register_schema(msgtype, "ros2msg", text.encode())
            self._channels[topic] = self._writer.register_channel(topic, "cdr", self._schemas[msgtype])
        return self._channels[topic]

    def write(self, topic: str, msgtype: str, cdr: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        self._writer.add_message(self._channel(topic, msgtype), log_time_ns, cdr, publish_time_ns)

    def close(self) -> None:
        self._writer.finish()
        self._file.close()


def record(
    session: Any,
    keys: Keys,
    out: str | Path,
    stop: threading.Event,
    ready: threading.Event | None = None,
    duration_s: float | None = None,
) -> RecordStats:
    """Record until ``stop`` is set (or ``duration_s`` passed); returns what was written and skipped."""
    inbox: queue.Queue[tuple[str, bytes, str, int]] = queue.Queue()

    def on_sample(s: Any) -> None:  # zenoh thread: hand over only
        inbox.put((str(s.key_expr), s.payload.to_bytes(), str(s.encoding), time.time_ns()))

    from bridge.tools.record_bag import open_recorder

    stats = RecordStats()
    rec = open_recorder(out)  # FILE.mcap, or a rosbag2 directory (bridge.tools.record_bag)
    sub = session.declare_subscriber(f"{keys.root}/**", on_sample)
    if ready is not None:
        ready.set()
    deadline = None if duration_s is None else time.monotonic() + duration_s
    try:
        while True:
            done = stop.is_set() or (deadline is not None and time.monotonic() >= deadline)
            try:
                key, payload, encoding, t_ns = inbox.get(timeout=0.05)
            except queue.Empty:
                if done:
                    break
                continue
            _write_one(rec, keys, key, payload, encoding, t_ns, stats)
    finally:
        sub.undeclare()
        while not inbox.empty():
            _write_one(rec, keys, *inbox.get_nowait(), stats)
        rec.close()
    return stats


def _write_one(
    rec: Any, keys: Keys, key: str, payload: bytes, encoding: str, t_ns: int, stats: RecordStats
) -> None:
    try:
        messages = convert(keys, key, payload, encoding)
    except (CodecError, UnicodeDecodeError) as exc:
        stats.skipped[getattr(exc, "reason", "bad_text")] += 1
        log.warning("record: skipped a sample on %s: %s", key, exc)
        return
    for topic, msgtype, cdr in messages:
        rec.write(topic, msgtype, cdr, t_ns, _stamp_ns(msgtype, cdr, t_ns))
        stats.written[topic] += 1


def _stamp_ns(msgtype: str, cdr: bytes, default: int) -> int:
    """The header stamp (ns) of a message that has one; ``default`` otherwise or when it is negative."""
    if msgtype == STRING:
        return default
    msg = ros_msgs.typestore().deserialize_cdr(cdr, msgtype)
    ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return ns if ns >= 0 else default
