"""``mua-nbv replay FILE.mcap``: a recorded session's inputs put back on the wire, in log-time order.

What goes back is what services consume: positions (CDR ``PointStamped`` on the position key), depth
frames (``Image`` + ``CameraInfo`` + camera ``PoseStamped`` joined by stamp into our depth frame) and the
plans asked (each ``plan/log`` message re-asks its request, with ``frames=<n>`` = the frames put so far
for that robot). Service outputs (beliefs, odometry, views, maps) are not replayed: fresh services
produce them again. Each reply is compared with the recorded choice.

Timing: the recorded log times (``rate`` 1.0), scaled, or as fast as possible (``rate`` None). A plan
query waits for its reply and each position for its belief (bounded), as the live loop did, so a fast
replay asks the same questions in the same state.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.errors import CodecError
from bridge.wire import ros as ros_msgs
from bridge.wire import ros_sensors as sensors
from bridge.wire.codecs import POSITION_CDR_ENCODING, decode_belief, decode_plan_reply, encode_depth
from bridge.wire.keys import Keys

log = logging.getLogger(__name__)

_DEPTH_PARTS = ("image", "camera_info", "camera_pose")


@dataclass
class PlanCheck:
    robot_id: str
    iteration: int
    recorded_index: int
    replayed_index: int | None
    recorded_pose: list[float]
    replayed_pose: list[float] | None
    error: str = ""

    @property
    def same(self) -> bool:
        if self.replayed_pose is None or self.replayed_index != self.recorded_index:
            return False
        return all(
            math.isclose(a, b, abs_tol=1e-9)
            for a, b in zip(self.recorded_pose, self.replayed_pose, strict=True)
        )


@dataclass
class McapReplayStats:
    positions: int = 0
    frames: int = 0
    plans: list[PlanCheck] = field(default_factory=list)
    beliefs_missed: int = 0
    skipped: int = 0
    wall_s: float = 0.0

    @property
    def same_plans(self) -> bool:
        return bool(self.plans) and all(p.same for p in self.plans)


def rebase(topic: str, keys: Keys) -> str:
    """The key of a recorded topic under this session's prefix (a recording may use another prefix)."""
    chunks = topic.strip("/").split("/")
    try:
        i = chunks.index("v1")
    except ValueError:
        raise CodecError("bad_key", f"topic {topic!r} is not one of our keys (no v1 chunk)") from None
    return "/".join([keys.root, *chunks[i + 1 :]])


def _input_stamp(topic: str, schema: str, data: bytes) -> float | None:
    """Source time of an input message (position or depth part); None for anything else."""
    if topic.endswith("/position") or topic.rpartition("/")[2] in _DEPTH_PARTS:
        msg = ros_msgs._deserialize(data, schema)
        return ros_msgs.seconds_from_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec)
    return None


def replay_order(messages: list[tuple[str, str, bytes, int]]) -> list[tuple[str, str, bytes, int]]:
    """Inputs in log-time order, each plan moved before the first input stamped after its ``t_s``.

    The live loop asks plan k (at t_{k-1}) before it sends the measurement and frame of t_k; the plan
    log is published after the reply and may arrive after them, so log time alone would let a replayed
    plan see a measurement its original never saw.
    """
    inputs: list[tuple[float | None, tuple[str, str, bytes, int]]] = []
    plans: list[tuple[float, tuple[str, str, bytes, int]]] = []
    for m in messages:
        topic, schema, data, _ = m
        if topic.endswith("/plan/log"):
            from bridge.tools.record import decode_string

            plans.append((float(json.loads(decode_string(data))["request"]["t_s"]), m))
        else:
            inputs.append((_input_stamp(topic, schema, data), m))
    out: list[tuple[str, str, bytes, int]] = []
    j = 0
    for stamp, m in inputs:
        while j < len(plans) and stamp is not None and stamp > plans[j][0]:
            out.append(plans[j][1])
            j += 1
        out.append(m)
    out.extend(p for _, p in plans[j:])
    return out


def read_messages(path: str | Path) -> list[tuple[str, str, bytes, int]]:
    """``[(topic, schema name, data, log_time_ns)]`` in log-time order (an MCAP file or a rosbag2 dir)."""
    from mcap.reader import make_reader

    from bridge.tools.record_bag import is_rosbag2, read_rosbag2

    if is_rosbag2(path):
        return read_rosbag2(path)

    with open(path, "rb") as f:
        reader = make_reader(f)
        return [
            (ch.topic, sc.name if sc is not None else "", bytes(msg.data), int(msg.log_time))
            for sc, ch, msg in reader.iter_messages(log_time_order=True)
        ]


class _Beliefs:
    """Times of the beliefs the estimator published (to wait for the one a position produces)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._times: set[float] = set()

    def on_sample(self, sample: Any) -> None:  # zenoh thread
        try:
            t = decode_belief(sample.payload.to_bytes()).current.t
        except CodecError:
            return
        with self._cond:
            self._times.add(t)
            self._cond.notify_all()

    def wait(self, t: float, timeout_s: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: t in self._times, timeout=timeout_s)


def replay_mcap(
    session: Any,
    keys: Keys,
    path: str | Path,
    *,
    rate: float | None = 1.0,
    stop: threading.Event | None = None,
    belief_wait_s: float = 2.0,
    plan_timeout_s: float = 20.0,
    progress: bool = False,
) -> McapReplayStats:
    """Put the inputs of a recording back (see the module docstring); returns counts and plan checks.
    ``progress``: a bar of the messages put back (on stderr)."""
    from tqdm import tqdm

    stats = McapReplayStats()
    messages = replay_order(read_messages(path))
    beliefs = _Beliefs()
    sub = session.declare_subscriber(keys.belief("*"), beliefs.on_sample)
    parts: dict[str, dict[str, bytes]] = {}
    frames: dict[str, int] = {}
    t0_wall, t0_log = time.monotonic(), messages[0][3] if messages else 0
    bar = tqdm(messages, unit="msg", disable=not progress, dynamic_ncols=True, leave=False)
    try:
        for topic, _schema, data, log_ns in bar:
            if stop is not None and stop.is_set():
                break
            if rate is not None:
                wait = (log_ns - t0_log) * 1e-9 / rate - (time.monotonic() - t0_wall)
                if wait > 0 and stop is not None:
                    stop.wait(wait)
                elif wait > 0:
                    time.sleep(wait)
            key = rebase(topic, keys)
            try:
                _replay_one(
                    session, keys, key, data, parts, frames, beliefs, belief_wait_s, plan_timeout_s, stats
                )
            except (CodecError, ValueError, KeyError) as exc:
                stats.skipped += 1
                log.warning("replay: skipped a message on %s: %s", topic, exc)
    finally:
        bar.close()
        sub.undeclare()
    stats.wall_s = time.monotonic() - t0_wall
    return stats


def _replay_one(
    session: Any,
    keys: Keys,
    key: str,
    data: bytes,
    parts: dict[str, dict[str, bytes]],
    frames: dict[str, int],
    beliefs: _Beliefs,
    belief_wait_s: float,
    plan_timeout_s: float,
    stats: McapReplayStats,
) -> None:
    if key.endswith("/position") and key.startswith(keys.root + "/target/"):
        t = ros_msgs.decode_point_stamped(data)[0]
        session.put(key, data, encoding=POSITION_CDR_ENCODING)
        stats.positions += 1
        if not beliefs.wait(t, belief_wait_s):
            stats.beliefs_missed += 1
        return
    head, _, part = key.rpartition("/")
    if part in _DEPTH_PARTS and head.endswith("/depth"):
        robot_id = keys.parse_robot(head)
        got = parts.setdefault(head, {})
        got[part] = data
        if len(got) == len(_DEPTH_PARTS):
            frame = sensors.depth_frame_from_ros(
                got["image"], got["camera_info"], got["camera_pose"], frames.get(robot_id, 0)
            )
            parts.pop(head)
            session.put(head, encode_depth(frame), encoding="application/octet-stream")
            frames[robot_id] = frames.get(robot_id, 0) + 1
            stats.frames += 1
        return
    if key.endswith("/plan/log"):
        from bridge.tools.record import decode_string

        entry = json.loads(decode_string(data))
        robot_id = keys.parse_robot(key)
        stats.plans.append(_ask(session, keys, robot_id, entry, frames.get(robot_id, 0), plan_timeout_s))


def _ask(
    session: Any, keys: Keys, robot_id: str, entry: dict[str, Any], n_frames: int, timeout_s: float
) -> PlanCheck:
    check = PlanCheck(
        robot_id=robot_id,
        iteration=int(entry["request"].get("iteration", -1)),
        recorded_index=int(entry["best_index"]),
        replayed_index=None,
        recorded_pose=[float(v) for v in entry["base_pose"]],
        replayed_pose=None,
    )
    payload = json.dumps(entry["request"]).encode()
    attachment = f"frames={n_frames}".encode()
    for reply in session.get(keys.plan(robot_id), payload=payload, attachment=attachment, timeout=timeout_s):
        if reply.ok is None:
            check.error = reply.err.payload.to_bytes().decode(errors="replace")[:200]
            continue
        result = decode_plan_reply(reply.ok.payload.to_bytes())
        check.replayed_index = int(result.best_index)
        check.replayed_pose = [float(v) for v in result.best.base_pose]
        break
    else:
        check.error = check.error or "no reply"
    return check
