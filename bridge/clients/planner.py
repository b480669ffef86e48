"""``PlannerPort`` over Zenoh: frames out on ``depth``, plans from the ``plan`` queryable.

``plan`` queries with a timeout and retries, and raises ``PlanTimeoutError`` after the last one; a
refusal by the planner (``PlanRemoteError``) is raised at once. When a planner (re)appears, the
episode's frames are sent again: the ones the estimator can still place in the object frame (at its
latest time) are fused, older ones are dropped by the planner (counted), so a restarted planner's map
starts again from the most recent frame. The plan query's attachment ``frames=<n>`` (frames sent this
episode) lets the planner fuse all of them before it plans.

With ``target_id`` every frame names the target it observes (attachment ``target=<id>``), so a planner
keeping one map per target (``maps = "target"``) fuses every robot's frames of it into one map. A
request naming a ``team`` is answered from a joint plan; its joint part is ``last_joint``.

``integrate`` waits (bounded, ``outcome_timeout_s``) for the planner's fusion outcome of the frame it
sent (``robot/{id}/fusion``, matched on the robot id, seq and time) and returns it as the in-process
``FusionOutcome``; a timeout, a dropped frame or a lost planner is a one-line warning, counted in
``fusion``, and returns None (the frame's pose is then unknown to the caller).

Only a reply from the planner this port is bound to counts, and only within the limits it sent
(``bridge.clients.plan_checks``): others are refused, counted (``refused``) and the query retried.
"""

from __future__ import annotations

import logging
import queue
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from bridge.clients.plan_checks import PlannerBinding, out_of_reach
from bridge.errors import BridgeError, CodecError, PlanRemoteError, PlanTimeoutError
from bridge.net.presence import Presence, wait_matched
from bridge.wire.keys import Keys

if TYPE_CHECKING:
    import zenoh

    from bridge.wire.plans import JointInfo
    from mapping import DepthFrame
    from planner import PlanRequest, PlanResult
    from planner.map_frame import FusionOutcome

log = logging.getLogger(__name__)

#: fusion outcomes waiting to be read (only the port's own robot's arrive; past this, newest dropped)
_OUTCOME_QUEUE = 64


@dataclass
class PlanAttempt:
    """One plan query as the client saw it (for reports and fault tests)."""

    iteration: int
    attempts: int
    degraded: bool
    reason: str
    latency_s: float


class ZenohPlannerPort:
    """``PlannerPort`` over Zenoh: frames out on ``depth``, plans from the ``plan`` queryable."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        robot_id: str = "robot0",
        timeout_s: float = 10.0,
        retries: int = 3,
        *,
        retry_backoff_s: float = 0.5,
        match_timeout_s: float = 10.0,
        planner_node_id: str | None = None,
        outcome_timeout_s: float = 5.0,
        target_id: str | None = None,
    ) -> None:
        if retries < 0 or timeout_s <= 0 or not outcome_timeout_s >= 0:
            raise BridgeError(
                "planner port needs retries >= 0, timeout_s > 0 and outcome_timeout_s >= 0, got "
                f"{retries}, {timeout_s}, {outcome_timeout_s}"
            )
        self.outcome_timeout_s = outcome_timeout_s  # 0: integrate does not wait for the outcome
        self.session = session
        self.keys = keys
        self.timeout_s = timeout_s
        self.retries = retries
        self.retry_backoff_s = retry_backoff_s
        self.match_timeout_s = match_timeout_s
        self.presence = Presence(session, keys, "planner")
        # The planner replies are trusted from (its zid, from its status); None: the first one seen.
        self.binding = PlannerBinding(session, keys, planner_node_id)
        self.refused = {"foreign": 0, "out_of_reach": 0}
        self.log: list[PlanAttempt] = []
        self.robot_id = robot_id
        self._publisher: Any = None
        self._outcome_sub: Any = None
        self._outcomes: queue.Queue[bytes] = queue.Queue(maxsize=_OUTCOME_QUEUE)
        self.fusion = {"received": 0, "timeout": 0, "dropped": 0, "malformed": 0, "overflow": 0}
        self._frames: list[bytes] = []
        self._generation = 0
        self.target_id = target_id
        self.last_joint: JointInfo | None = None  # the joint part of the last reply (None: single)
        self.start_episode(robot_id)

    def start_episode(self, episode_id: str) -> None:
        if self._publisher is not None:
            self._publisher.undeclare()
        if self._outcome_sub is not None:
            self._outcome_sub.undeclare()
        self.robot_id = episode_id
        import zenoh

        from bridge.wire.codecs import DEPTH_ENCODING

        # Declared before the first frame goes out, so no outcome of this episode can be missed.
        self._outcome_sub = self.session.declare_subscriber(self.keys.fusion(episode_id), self._on_outcome)

        # BLOCK: a dropped frame would change the map (the default congestion control drops).
        self._publisher = self.session.declare_publisher(
            self.keys.depth(episode_id),
            encoding=DEPTH_ENCODING,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self._frames = []
        self._generation = self.presence.generation

    @property
    def _attachment(self) -> bytes | None:
        return None if self.target_id is None else f"target={self.target_id}".encode()

    def integrate(self, frame: DepthFrame) -> FusionOutcome | None:
        from bridge.wire.codecs import encode_depth

        payload = encode_depth(frame)
        self._frames.append(payload)  # kept: a restarted planner gets the episode's frames again
        if self._sync_frames():
            return self._await_outcome(frame)
        if not self.presence.alive or not wait_matched(self._publisher, self.match_timeout_s):
            log.warning(
                "planner port: no planner subscribes to %s; frame t=%r kept for resending",
                self.keys.depth(self.robot_id),
                frame.t_s,
            )
            return None
        self._publisher.put(payload, attachment=self._attachment)
        return self._await_outcome(frame)

    def _on_outcome(self, sample: Any) -> None:  # zenoh thread: hand over only
        try:
            self._outcomes.put_nowait(sample.payload.to_bytes())
        except queue.Full:
            self.fusion["overflow"] += 1

    def _await_outcome(self, frame: DepthFrame) -> FusionOutcome | None:
        """The planner's outcome of ``frame`` (same robot, seq and time), or None (warned, counted)."""
        from bridge.wire.fusion import decode_fusion

        if self.outcome_timeout_s == 0:
            return None
        deadline = time.monotonic() + self.outcome_timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                payload = self._outcomes.get(timeout=min(left, 0.1))
            except queue.Empty:
                if not self.presence.alive:
                    break  # the planner left: its outcome will not come
                continue
            try:
                msg = decode_fusion(payload)
            except CodecError as exc:
                self.fusion["malformed"] += 1
                log.warning("planner port: fusion outcome of %s refused: %s", self.robot_id, exc)
                continue
            if msg.robot_id != self.robot_id or msg.seq != frame.seq or msg.t != frame.t_s:
                continue  # an earlier frame's (e.g. after a timeout, or frames sent again)
            self.fusion["received"] += 1
            if msg.dropped is not None:
                self.fusion["dropped"] += 1
                log.warning("planner port: frame seq %d dropped by the planner: %s", frame.seq, msg.dropped)
                return None
            key = f"pose.{msg.pose_status}"
            self.fusion[key] = self.fusion.get(key, 0) + 1
            return msg.outcome()
        self.fusion["timeout"] += 1
        log.warning(
            "planner port: no fusion outcome of frame seq %d t=%r of %s within %.1f s",
            frame.seq,
            frame.t_s,
            self.robot_id,
            self.outcome_timeout_s,
        )
        return None

    def plan(self, request: PlanRequest) -> PlanResult:
        from bridge.wire.codecs import decode_error, encode_plan_request
        from bridge.wire.plans import decode_plan_reply_joint

        payload = encode_plan_request(request, self.robot_id)
        t0 = time.monotonic()
        reason = ""
        for attempt in range(1, self.retries + 2):
            result_payload, err_payload = self._query(payload)
            if result_payload is not None:
                result, joint = decode_plan_reply_joint(result_payload)
                why = out_of_reach(result, request)
                if why is not None:
                    self.refused["out_of_reach"] += 1
                    reason = f"reply refused: {why} and not flagged degraded"
                    result_payload = None
            if result_payload is not None:
                self.last_joint = joint
                self.log.append(
                    PlanAttempt(
                        request.iteration,
                        attempt,
                        bool(result.degraded),
                        str(result.degraded_reason),
                        time.monotonic() - t0,
                    )
                )
                return result
            if err_payload is not None:
                try:
                    remote_reason = decode_error(err_payload)
                except CodecError:
                    # Not the planner's error payload: zenoh's own (e.g. "Timeout"); worth a retry.
                    reason = "query error: " + err_payload.decode("utf-8", "replace")[:120]
                else:
                    raise PlanRemoteError(remote_reason)  # the planner refused this request: no retry
            elif not reason.startswith("reply refused"):
                reason = "no planner answered"
            log.warning(
                "plan query %s (iteration %d) failed within %.1f s: %s (attempt %d of %d)",
                self.keys.plan(self.robot_id),
                request.iteration,
                self.timeout_s,
                reason,
                attempt,
                self.retries + 1,
            )
            if attempt <= self.retries:
                # A planner being restarted needs a moment; waiting for its token avoids spending a
                # whole timeout on a query nobody can receive.
                self.presence.wait_alive(self.retry_backoff_s)
        raise PlanTimeoutError(
            f"plan query {self.keys.plan(self.robot_id)} (iteration {request.iteration}) unanswered after "
            f"{self.retries + 1} attempts of {self.timeout_s:.1f} s: {reason}"
        )

    def close(self) -> None:
        if self._publisher is not None:
            self._publisher.undeclare()
            self._publisher = None
        if self._outcome_sub is not None:
            self._outcome_sub.undeclare()
            self._outcome_sub = None
        self.presence.close()
        self.binding.close()

    def _query(self, payload: bytes) -> tuple[bytes | None, bytes | None]:
        """``(reply payload, None)``, ``(None, error payload)`` or ``(None, None)`` when nobody answered."""
        if not self.presence.alive:
            self.presence.wait_alive(min(self.timeout_s, 2.0))
        self._sync_frames()  # a restarted planner gets the frames before the query that counts them
        # The attachment says how many frames were sent, so the planner fuses all of them first.
        attachment = f"frames={len(self._frames)}".encode()
        zid = self.binding.wait(min(self.timeout_s, 3.0))
        if zid is None:
            log.warning("plan client: no planner status seen yet, so no planner to trust")
            return None, None
        import zenoh

        # Every queryable answers and nothing is merged: the bound planner's reply is picked by its zid.
        others: list[Any] = []
        for reply in self.session.get(
            self.keys.plan(self.robot_id),
            payload=payload,
            attachment=attachment,
            timeout=self.timeout_s,
            target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
        ):
            if _replier(reply) == zid:
                self._ignore(others, zid)
                return _payloads(reply)
            others.append(reply)
        if not others:
            return None, None
        # None from the bound session: if our planner restarted, its first status may still be on its way.
        new_zid = self.binding.wait_change(zid, min(self.timeout_s, 2.0))
        for reply in others:
            if new_zid is not None and _replier(reply) == new_zid:
                self._ignore([r for r in others if r is not reply], new_zid)
                return _payloads(reply)
        self._ignore(others, new_zid or zid)
        return None, None

    def _ignore(self, replies: list[Any], zid: str) -> None:
        """Count and log replies from sessions other than the bound planner's."""
        if not replies:
            return
        self.refused["foreign"] += len(replies)
        log.warning(
            "plan client: ignored %d reply(ies) from sessions %s (bound to planner %s, session %s)",
            len(replies),
            sorted({str(_replier(r)) for r in replies}),
            self.binding.node_id,
            zid,
        )

    def _sync_frames(self) -> bool:
        """If a planner (re)appeared since the frames were sent, send every frame of the episode to it.

        True when the history was sent (the newest frame included)."""
        if self._generation == self.presence.generation or not self.presence.alive:
            return False
        if not wait_matched(self._publisher, self.match_timeout_s):
            return False
        self._generation = self.presence.generation
        if self._frames:
            log.warning(
                "planner (re)appeared: sending the %d frames of %s again", len(self._frames), self.robot_id
            )
        for p in self._frames:
            self._publisher.put(p, attachment=self._attachment)
        return True


def _replier(reply: Any) -> str | None:
    rid = reply.replier_id
    return None if rid is None else str(rid.zid)


def _payloads(reply: Any) -> tuple[bytes | None, bytes | None]:
    if reply.ok is not None:
        return reply.ok.payload.to_bytes(), None
    if reply.err is not None:
        return None, reply.err.payload.to_bytes()
    return None, None
