"""The one table of wire messages: per message its key, codecs, who produces and consumes it, its ROS 2
type and key, and its recorder channels.

Read by the access-control builder (``bridge.tools.acl``: who may send what on which key), the recorder
(``bridge.tools.record``: which keys become which channels), ``docs/wire.md`` (its index table is
``markdown_table()``) and the codec round-trip, malformed-input and access-control tests (parametrized
over ``MESSAGES``). A new message is a row here, its codec and its two ends.

Roles are those of the certificates (``mua-nbv certs``): ``drone``, ``robot``, ``estimator``,
``planner``, ``sim`` (a simulator: drone and robot at once), ``ros`` (what carries ROS 2 traffic into
our keys); ``EVERY`` is every role.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

from bridge.wire import beliefs, codecs, fusion, plans, pose, ros, ros_sensors

ROLES = ("drone", "robot", "estimator", "planner", "sim", "ros")
EVERY = ROLES
STRING = "std_msgs/msg/String"

#: what the access control lets a role send (zenoh message kinds)
PUT, REPLY, QUERY, TOKEN = "put", "reply", "query", "liveliness_token"
_ESTIMATOR_SENDS = (PUT, REPLY, TOKEN)  # every estimator output key allows all three (unchanged)
_PLANNER_SENDS = (PUT, TOKEN)  # likewise for the planner's outputs


@dataclass(frozen=True)
class Codec:
    """One payload form of a message: ``encode(...) -> bytes`` and ``decode(payload)``, both pure; the
    zenoh ``encoding`` it is put with (``""``: none, as ROS 2 bridges put)."""

    name: str
    encoding: str
    encode: Callable[..., bytes]
    decode: Callable[[bytes], Any]


@dataclass(frozen=True)
class RosKey:
    """The message's own ROS 2 key (``bridge.wire.ros_keys``) and who may put on it; ``rmw_only``: only
    under rmw_zenoh (with zenoh-bridge-ros2dds our key already is the topic)."""

    producers: tuple[str, ...]
    rmw_only: bool = False


@dataclass(frozen=True)
class Message:
    """One row. ``key`` is under ``{prefix}/v1/`` with ``{id}`` / ``{node}`` chunks; ``sends``: the zenoh
    messages its producers send on it (checked on ingress); ``consumers``: roles, or a tool
    (``recorder``); ``queriers``: who may query it (a queryable); ``record``: the recorder's channels,
    ``(suffix after the key, ROS 2 type)`` (one suffix twice: the type depends on the payload's form);
    ``no_codec``: why a row has no codec (None when it has one)."""

    name: str
    key: str
    producers: tuple[str, ...]
    consumers: tuple[str, ...]
    sends: tuple[str, ...]
    codecs: tuple[Codec, ...] = ()
    queriers: tuple[str, ...] = ()
    ros_type: str | None = None
    ros_key: RosKey | None = None
    record: tuple[tuple[str, str], ...] = ()
    no_codec: str | None = None

    def key_expr(self, root: str) -> str:
        """The key with every id chunk a wildcard, under ``root`` (``{prefix}/v1``)."""
        return f"{root}/{self.key.replace('{id}', '*').replace('{node}', '*')}"


def _cdr(msgtype: str) -> str:
    return f"application/cdr;{msgtype}"


_POSITION = (
    Codec("json", codecs.POSITION_JSON_ENCODING, codecs.encode_position,
          partial(codecs.decode_position, encoding=codecs.POSITION_JSON_ENCODING)),
    Codec("cdr", codecs.POSITION_CDR_ENCODING, codecs.encode_position_cdr,
          partial(codecs.decode_position, encoding=codecs.POSITION_CDR_ENCODING)),
)  # fmt: skip
_POSE = (
    Codec("json", pose.POSE_JSON_ENCODING, pose.encode_pose,
          partial(pose.decode_pose, encoding=pose.POSE_JSON_ENCODING)),
    Codec("cdr", _cdr(pose.POSE_STAMPED), pose.encode_pose_cdr,
          partial(pose.decode_pose, encoding=_cdr(pose.POSE_STAMPED))),
)  # fmt: skip
_POSE_STAMPED = Codec(
    "cdr", _cdr(ros_sensors.POSE_STAMPED), ros_sensors.encode_pose_stamped, ros_sensors.decode_pose_stamped
)

MESSAGES: tuple[Message, ...] = (
    Message("position", "target/{id}/position", ("drone", "sim", "ros"), ("estimator",), (PUT, REPLY),
            _POSITION, ros_type=ros.POINT_STAMPED, ros_key=RosKey(("drone", "sim", "ros")),
            record=(("", ros.POINT_STAMPED),)),
    Message("pose", "target/{id}/pose", ("planner",), ("estimator",), _PLANNER_SENDS, _POSE,
            ros_type=pose.POSE_STAMPED, record=(("", pose.POSE_STAMPED), ("", STRING))),
    Message("belief", "target/{id}/belief", ("estimator",), ("planner", "robot", "sim"), _ESTIMATOR_SENDS,
            (Codec("json", codecs.BELIEF_ENCODING, beliefs.encode_belief, beliefs.decode_belief),),
            record=(("", STRING),)),
    Message("belief_at", "target/{id}/belief/at", ("estimator",), ("planner", "robot", "sim"),
            _ESTIMATOR_SENDS,
            (Codec("reply", codecs.BELIEF_ENCODING, beliefs.encode_belief_single,
                   beliefs.decode_belief_single),
             Codec("error", "application/json", plans.encode_error, plans.decode_error)),
            queriers=("planner", "robot", "sim")),
    Message("odom", "target/{id}/odom", ("estimator",), ("ros",), _ESTIMATOR_SENDS,
            (Codec("cdr", codecs.ODOM_ENCODING, ros.encode_odometry, ros.decode_odometry),),
            ros_type=ros.ODOMETRY, ros_key=RosKey(("ros",), rmw_only=True), record=(("", ros.ODOMETRY),)),
    Message("depth", "robot/{id}/depth", ("robot", "sim", "ros"), ("planner",), (PUT,),
            (Codec("binary", codecs.DEPTH_ENCODING, codecs.encode_depth, codecs.decode_depth),),
            record=(("/image", ros_sensors.IMAGE), ("/camera_info", ros_sensors.CAMERA_INFO),
                    ("/camera_pose", ros_sensors.POSE_STAMPED))),
    Message("depth_image", "robot/{id}/depth/image", ("robot", "sim", "ros"), ("ros",), (PUT,),
            (Codec("cdr", "", ros_sensors.encode_depth_image, ros_sensors.decode_depth_image),),
            ros_type=ros_sensors.IMAGE, ros_key=RosKey(("robot", "sim", "ros"))),
    Message("depth_camera_info", "robot/{id}/depth/camera_info", ("robot", "sim", "ros"), ("ros",), (PUT,),
            (Codec("cdr", "", ros_sensors.encode_camera_info, ros_sensors.decode_camera_info),),
            ros_type=ros_sensors.CAMERA_INFO, ros_key=RosKey(("robot", "sim", "ros"))),
    Message("depth_camera_pose", "robot/{id}/depth/camera_pose", ("robot", "sim", "ros"), ("ros",), (PUT,),
            (Codec("cdr", "", ros_sensors.encode_pose_stamped, ros_sensors.decode_pose_stamped),),
            ros_type=ros_sensors.POSE_STAMPED, ros_key=RosKey(("robot", "sim", "ros"))),
    Message("plan", "robot/{id}/plan", ("planner",), ("robot", "sim"), (REPLY,),
            (Codec("request", "application/json", plans.encode_plan_request, plans.decode_plan_request),
             Codec("reply", "application/json", plans.encode_plan_reply, plans.decode_plan_reply),
             Codec("error", "application/json", plans.encode_plan_error, plans.decode_error)),
            queriers=("robot", "sim")),
    Message("fusion", "robot/{id}/fusion", ("planner",), ("robot", "sim"), _PLANNER_SENDS,
            (Codec("json", fusion.FUSION_ENCODING, fusion.encode_fusion, fusion.decode_fusion),)),
    Message("view", "robot/{id}/view", ("planner",), ("robot",), _PLANNER_SENDS, (_POSE_STAMPED,),
            ros_type=ros_sensors.POSE_STAMPED, ros_key=RosKey(("planner",)),
            record=(("", ros_sensors.POSE_STAMPED),)),
    Message("goal", "robot/{id}/goal", ("planner",), ("robot",), _PLANNER_SENDS, (_POSE_STAMPED,),
            ros_type=ros_sensors.POSE_STAMPED, ros_key=RosKey(("planner",)),
            record=(("", ros_sensors.POSE_STAMPED),)),
    Message("map", "robot/{id}/map", ("planner",), ("ros",), _PLANNER_SENDS,
            (Codec("cdr", _cdr(ros_sensors.POINT_CLOUD2), ros_sensors.encode_point_cloud,
                   ros_sensors.decode_point_cloud),),
            ros_type=ros_sensors.POINT_CLOUD2, ros_key=RosKey(("planner",)),
            record=(("", ros_sensors.POINT_CLOUD2),)),
    Message("plan_log", "robot/{id}/plan/log", ("planner",), ("recorder",), _PLANNER_SENDS,
            (Codec("json", "application/json", plans.encode_plan_log, plans.decode_plan_log),),
            record=(("", STRING),)),
    Message("status", "status/{node}/{id}", EVERY, EVERY, (PUT, TOKEN, REPLY),
            no_codec="counters for people and tests (bridge.nodes.counters), free-form by node"),
    Message("alive_estimator", "alive/estimator/{id}", ("estimator",), ("planner", "robot", "sim"),
            _ESTIMATOR_SENDS, no_codec="a liveliness token: no payload"),
    Message("alive_planner", "alive/planner/{id}", ("planner",), ("robot", "sim"), _PLANNER_SENDS,
            no_codec="a liveliness token: no payload"),
    Message("alive_sim", "alive/sim/{id}", EVERY, EVERY, (PUT, TOKEN, REPLY),
            no_codec="a liveliness token: no payload"),
    Message("alive_replay", "alive/replay/{id}", EVERY, EVERY, (PUT, TOKEN, REPLY),
            no_codec="a liveliness token: no payload"),
)  # fmt: skip

BY_NAME = {m.name: m for m in MESSAGES}


def match(root: str, key: str) -> Message | None:
    """The row whose key ``key`` (a concrete key under ``root``) is, or None."""
    if not key.startswith(root + "/"):
        return None
    chunks = key[len(root) + 1 :].split("/")
    for m in MESSAGES:
        pattern = m.key.split("/")
        if len(pattern) == len(chunks) and all(
            p == c or (p in ("{id}", "{node}") and c) for p, c in zip(pattern, chunks, strict=True)
        ):
            return m
    return None


def markdown_table() -> str:
    """The index table of ``docs/wire.md`` (a test checks the doc holds exactly this)."""

    def roles(names: tuple[str, ...]) -> str:
        return "every role" if names == EVERY else ", ".join(names)

    lines = [
        "| message | key (under `{prefix}/v1/`) | producers → consumers | codecs | ROS 2 type | recorded |",
        "|---|---|---|---|---|---|",
    ]
    for m in MESSAGES:
        flow = f"{roles(m.producers)} → {roles(m.consumers)}"
        if m.queriers:
            flow = f"{roles(m.queriers)} query, {roles(m.producers)} reply"
        forms = ", ".join(f"{c.name} (`{c.encoding or 'no encoding'}`)" for c in m.codecs) or m.no_codec
        ros_type = f"`{m.ros_type}`" if m.ros_type else "—"
        if m.ros_key is not None:
            ros_type += " (own ROS 2 key" + (", rmw_zenoh" if m.ros_key.rmw_only else "") + ")"
        recorded = ", ".join(f"`{suffix or '.'}` {t.rsplit('/', 1)[-1]}" for suffix, t in m.record) or "—"
        lines.append(f"| `{m.name}` | `{m.key}` | {flow} | {forms} | {ros_type} | {recorded} |")
    return "\n".join(lines) + "\n"
