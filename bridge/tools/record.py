"""``mua-nbv record``: the project's keys written as ROS 2 channels of one MCAP file (Foxglove, ``ros2 bag``).

Every channel is a ROS 2 topic (our key with a leading ``/``) with its ``ros2msg`` schema and CDR
messages; the log time is the wall time of arrival (ns), the publish time the message's own stamp.

Which keys are recorded, on which channels and with which types, is the message table's
(``bridge.wire.messages``, its ``record`` column; docs/wire.md).
Status and liveliness keys are not recorded. Zenoh callbacks only queue the samples; the writer runs
in the recorder's own thread. A sample that cannot be converted is counted and skipped.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.errors import CodecError
from bridge.tools.record_bag import open_recorder
from bridge.wire import messages
from bridge.wire import ros as ros_msgs
from bridge.wire import ros_sensors as sensors
from bridge.wire.keys import Keys

log = logging.getLogger(__name__)

STRING = messages.STRING
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"


def encode_string(text: str) -> bytes:
    """CDR ``std_msgs/msg/String``."""
    ts = ros_msgs.typestore()
    return bytes(ts.serialize_cdr(ts.types[STRING](data=text), STRING))


def decode_string(payload: bytes) -> str:
    return str(ros_msgs._deserialize(bytes(payload), STRING).data)


def _position(payload: bytes, encoding: str) -> list[tuple[str, bytes]]:
    from bridge.wire import codecs

    m = codecs.decode_position(payload, encoding)
    return [(ros_msgs.POINT_STAMPED, ros_msgs.encode_point_stamped(m.t, m.x, m.y, m.frame))]


def _belief(payload: bytes, encoding: str) -> list[tuple[str, bytes]]:
    from bridge.wire import codecs

    codecs.decode_belief(payload)  # only valid beliefs are recorded
    return [(STRING, encode_string(payload.decode()))]


def _odom(payload: bytes, encoding: str) -> list[tuple[str, bytes]]:
    ros_msgs.decode_odometry(payload)
    return [(ros_msgs.ODOMETRY, payload)]


def _pose(payload: bytes, encoding: str) -> list[tuple[str, bytes]]:
    cdr = encoding.startswith("application/cdr")
    return [(POSE_COV, payload) if cdr else (STRING, encode_string(payload.decode()))]


def _depth(payload: bytes, encoding: str) -> list[tuple[str, bytes]]:
    from bridge.wire import codecs

    image, info, pose = sensors.depth_frame_to_ros(codecs.decode_depth(payload))
    return [(sensors.IMAGE, image), (sensors.CAMERA_INFO, info), (sensors.POSE_STAMPED, pose)]


def _as_is(msgtype: str) -> Converter:
    return lambda payload, encoding: [(msgtype, payload)]


def _text(payload: bytes, encoding: str) -> list[tuple[str, bytes]]:
    return [(STRING, encode_string(payload.decode()))]


Converter = Callable[[bytes, str], list[tuple[str, bytes]]]
#: per recorded message (``bridge.wire.messages``: the rows with ``record`` channels), its messages in
#: the order of the row's channels
CONVERTERS: dict[str, Converter] = {
    "position": _position,
    "belief": _belief,
    "odom": _odom,
    "pose": _pose,
    "depth": _depth,
    "view": _as_is(sensors.POSE_STAMPED),
    "goal": _as_is(sensors.POSE_STAMPED),
    "map": _as_is(sensors.POINT_CLOUD2),
    "plan_log": _text,
}


def convert(keys: Keys, key: str, payload: bytes, encoding: str) -> list[tuple[str, str, bytes]]:
    """``[(topic, msgtype, cdr)]`` for one sample of ours ([] for keys that are not recorded): the
    channels of its row of the message table, each a ROS 2 topic (our key with a leading ``/``)."""
    row = messages.match(keys.root, key)
    if row is None or not row.record:
        return []
    out = CONVERTERS[row.name](payload, encoding)
    suffixes = list(dict.fromkeys(suffix for suffix, _ in row.record))
    return [(f"/{key}{suffix}", msgtype, cdr) for suffix, (msgtype, cdr) in zip(suffixes, out, strict=True)]


@dataclass
class RecordStats:
    written: Counter[str] = field(default_factory=Counter)
    skipped: Counter[str] = field(default_factory=Counter)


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
