"""What ``mua-nbv ros`` adds in rmw_zenoh mode so ROS 2 tools see us: graph tokens and the plan service.

- Liveliness tokens (``bridge.wire.ros_tokens``) for one node ``mua_nbv_<node id>`` and its entities on
  the concrete ids of ``[ros] targets`` / ``robots``: subscriptions (MS) to positions, poses and depth
  parts (best effort), publishers (MP) of odometry, view, goal, map and plan status (reliable; the map and
  status transient local), and the service server (SS) ``/<prefix>/v1/robot/<id>/plan``
  (``nav_msgs/srv/GetPlan``). ``ros2 topic list`` / ``ros2 service list`` read them, and ``ros2 service
  call`` waits for the SS token before it asks.
- The plan service: a queryable on ``<domain>/<prefix>/v1/robot/<id>/plan/nav_msgs::srv::dds_::GetPlan_/
  <hash>`` declared ``complete=True``; the request is CDR, the reply CDR ``GetPlan_Response`` with the
  attachment rmw_zenoh's client requires (the request's sequence number, the reply time in ns, the
  request's client GID). rmw_zenoh clients wait without a timeout; a failed plan is an empty path, and
  the reason goes to ``robot/<id>/plan/status`` (JSON ``std_msgs/String``), as in the native node.

The queryable callback only queues the query; a thread of this object answers them in order.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from typing import Any

from bridge.errors import BridgeError, CodecError
from bridge.wire import ros_sensors as sensors
from bridge.wire.keys import Keys
from bridge.wire.ros import ODOMETRY, POINT_STAMPED
from bridge.wire.ros_keys import RosConfig, dds_type_name, decode_attachment, encode_attachment, topic_of_key
from bridge.wire.ros_keys import type_hash as msg_hash
from bridge.wire.ros_plan import (
    GET_PLAN_DDS,
    GET_PLAN_HASH,
    decode_get_plan_request,
    encode_get_plan_response,
)
from bridge.wire.ros_tokens import entity_token, node_token, qos_chunk

log = logging.getLogger(__name__)

STRING = "std_msgs/msg/String"
POSE_COV = "geometry_msgs/msg/PoseWithCovarianceStamped"
_SENSOR = qos_chunk(reliable=False, depth=5)
_RELIABLE = qos_chunk()
_LATCHED = qos_chunk(transient_local=True, depth=1)


class RmwZenohFace:
    """Graph tokens and the plan service of the gateway in rmw_zenoh mode (``close`` undeclares all)."""

    def __init__(self, session: Any, keys: Keys, config: RosConfig, node_id: str) -> None:
        self.session, self.keys, self.config = session, keys, config
        self.node = f"mua_nbv_{node_id}"
        self.counters: Counter[str] = Counter()
        self._tokens: list[Any] = []
        self._queryables: list[Any] = []
        self._inbox: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=256)
        self._ports: dict[str, Any] = {}
        self._iteration: Counter[str] = Counter()
        self._seq = 0
        self._thread: threading.Thread | None = None

    def hash_of(self, msgtype: str) -> str:
        if self.config.distro == "humble":
            return "TypeHashNotSupported"
        return GET_PLAN_HASH if msgtype == "nav_msgs/srv/GetPlan" else msg_hash(msgtype)

    def token_keys(self, zid: str) -> list[str]:
        """Every liveliness key this face declares (node first)."""
        d, k, cfg = self.config.domain_id, self.keys, self.config
        entities: list[tuple[str, str, str, str, str]] = []  # kind, our key, dds type, hash type, qos
        for tid in cfg.targets:
            entities += [
                ("MS", k.position(tid), dds_type_name(POINT_STAMPED), POINT_STAMPED, _SENSOR),
                ("MS", k.pose(tid), dds_type_name(POSE_COV), POSE_COV, _SENSOR),
                ("MP", k.odom(tid), dds_type_name(ODOMETRY), ODOMETRY, _RELIABLE),
            ]
        for rid in cfg.robots:
            root = f"{k.root}/robot/{rid}"
            for part, msgtype in (
                ("image", sensors.IMAGE),
                ("camera_info", sensors.CAMERA_INFO),
                ("camera_pose", sensors.POSE_STAMPED),
            ):
                entities.append(("MS", f"{root}/depth/{part}", dds_type_name(msgtype), msgtype, _SENSOR))
            for leaf, msgtype, qos in (
                ("view", sensors.POSE_STAMPED, _RELIABLE),
                ("goal", sensors.POSE_STAMPED, _RELIABLE),
                ("map", sensors.POINT_CLOUD2, _LATCHED),
                ("plan/status", STRING, _LATCHED),
            ):
                entities.append(("MP", f"{root}/{leaf}", dds_type_name(msgtype), msgtype, qos))
            entities.append(("SS", k.plan(rid), GET_PLAN_DDS, "nav_msgs/srv/GetPlan", _RELIABLE))
        out = [node_token(d, zid, 0, self.node)]
        for eid, (kind, key, dds, hashed, qos) in enumerate(entities, start=1):
            out.append(
                entity_token(
                    d, zid, 0, eid, kind, self.node, topic_of_key(key), dds, self.hash_of(hashed), qos
                )
            )
        return out

    def service_key(self, robot_id: str) -> str:
        """The zenoh key of the plan service of ``robot_id``."""
        topic = topic_of_key(self.keys.plan(robot_id))[1:]
        return f"{self.config.domain_id}/{topic}/{GET_PLAN_DDS}/{self.hash_of('nav_msgs/srv/GetPlan')}"

    def start(self, stop: threading.Event) -> None:
        """Declare tokens and queryables; answer plan queries until ``stop``."""
        from bridge.clients import ZenohPlannerPort

        zid = str(self.session.info.zid())
        for key in self.token_keys(zid):
            self._tokens.append(self.session.liveliness().declare_token(key))
        for rid in self.config.robots:
            self._ports[rid] = ZenohPlannerPort(
                self.session,
                self.keys,
                rid,
                timeout_s=self.config.plan_timeout_s,
                retries=0,
                outcome_timeout_s=0.0,
                match_timeout_s=1.0,
            )
            self._queryables.append(
                self.session.declare_queryable(self.service_key(rid), self._hand(rid), complete=True)
            )
        self._thread = threading.Thread(target=self._loop, args=(stop,), name="rmw-zenoh-plans", daemon=True)
        self._thread.start()

    def _hand(self, robot_id: str) -> Any:
        def on_query(q: Any) -> None:  # zenoh thread: hand over only
            try:
                self._inbox.put_nowait((robot_id, q))
            except queue.Full:
                self.counters["plan.overflow"] += 1
                with q:
                    pass

        return on_query

    def _loop(self, stop: threading.Event) -> None:
        while not stop.is_set():
            try:
                rid, q = self._inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            with q:  # finalized here, whatever happens: the caller never waits on a dropped call
                try:
                    self._answer(rid, q)
                except CodecError as exc:
                    self.counters[f"plan.rejected.{exc.reason}"] += 1
                    log.warning("ros gateway: plan call for %s refused: %s", rid, exc)

    def _answer(self, robot_id: str, q: Any) -> None:
        from bridge.ros import plan_service

        if q.attachment is None:
            raise CodecError("bad_value", "plan call without rmw_zenoh's attachment")
        seq, _, gid = decode_attachment(q.attachment.to_bytes())
        request = decode_get_plan_request(q.payload.to_bytes() if q.payload is not None else b"")
        self._iteration[robot_id] += 1  # plans are numbered 1, 2, ... as an episode's
        iteration = self._iteration[robot_id]
        t_exec = plan_service.stamp_s(request.goal.header)
        result, reason = None, ""
        try:
            req = plan_service.plan_request_from_ros(request, iteration, self.config)
            t_exec = req.t_exec_s
            result = self._ports[robot_id].plan(req)
        except (BridgeError, ValueError) as exc:  # refused or timed out: an answer all the same
            reason = f"{type(exc).__name__}: {exc}"
            log.warning("ros gateway: plan %d of %s failed: %s", iteration, robot_id, reason)
        self._status(robot_id, plan_service.status_json(iteration, t_exec, result, reason), t_exec)
        attachment = encode_attachment(seq, time.time_ns(), gid)
        q.reply(q.key_expr, encode_get_plan_response(result, t_exec), attachment=attachment)
        self.counters["plan.answered" if result is not None else "plan.failed"] += 1

    def _status(self, robot_id: str, text: str, t_s: float) -> None:
        from bridge.wire.ros import typestore
        from bridge.wire.ros_keys import RosKeys, make_gid

        ts = typestore()
        payload = bytes(ts.serialize_cdr(ts.types[STRING](data=text), STRING))
        key = RosKeys(self.config).publication(f"{self.keys.root}/robot/{robot_id}/plan/status", STRING)
        self._seq += 1
        att = encode_attachment(self._seq, round(max(t_s, 0.0) * 1e9), make_gid(self.node, key))
        self.session.put(key, payload, attachment=att)

    def close(self) -> None:
        if self._thread is not None:
            self._thread.join(self.config.plan_timeout_s + 6.0)
        for q in self._queryables:
            q.undeclare()
        for t in self._tokens:
            t.undeclare()
        for port in self._ports.values():
            port.close()
        self._queryables, self._tokens, self._ports = [], [], {}
