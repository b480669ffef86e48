"""The planner service's ingest stage: what zenoh's threads hand over, bounded (a stage of ``PlannerNode``).

Depth samples go to the per-robot ``FrameInbox`` (refused there from their length, the oldest waiting
dropped past its bounds); every other input becomes an ``Event`` on one queue the loop reads. The
inputs peers send (beliefs, plan queries) are refused over the JSON size limit or past ``max_events``
waiting (``events.dropped_overflow``; a plan is answered with an error). The node's own inputs (its
query answers, liveliness, the estimator's status) are never refused.
"""

from __future__ import annotations

import queue
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError
from bridge.nodes.planner_plans import reply_error
from bridge.nodes.planner_state import parse_target_attachment, reject

if TYPE_CHECKING:
    from bridge.nodes.belief_queries import Replies
    from bridge.nodes.counters import Counters
    from bridge.nodes.planner_inbox import FrameInbox
    from bridge.wire.keys import Keys


@dataclass
class Event:
    kind: str  # "wake" | "belief" | "plan" | "alive" | "estimator_status" | "belief_at"
    item: Any
    t_rx: float = field(default_factory=time.monotonic)


@dataclass
class Ingest:
    """Callbacks for zenoh's threads: they only hand over, and ``events`` is what the loop reads."""

    keys: Keys
    counters: Counters
    inbox: FrameInbox
    max_events: int
    events: queue.Queue[Event] = field(default_factory=queue.Queue)

    def put(self, kind: str, item: Any) -> None:
        """One of the node's own inputs (never refused)."""
        self.events.put(Event(kind, item))

    def on_query_done(self, qid: int, replies: Replies) -> None:
        self.put("belief_at", (qid, replies))

    def on_depth_sample(self, sample: Any) -> None:
        try:
            robot_id = self.keys.parse_robot(str(sample.key_expr))
            target_id = parse_target_attachment(sample.attachment)  # the target the frame observes
        except CodecError as exc:
            reject(self.counters, "depth", exc)
            return
        if self.inbox.offer(robot_id, sample.payload, target_id):
            self._wake()

    def _wake(self) -> None:
        if self.events.empty():  # the loop may be waiting on the queue: frames are work too
            self.events.put(Event("wake", None))

    def offer(self, ev: Event) -> None:
        """A peer's belief or plan query, unless it is over the JSON size limit or the event queue is
        full (then refused and counted): what waits is at most ``max_events`` x ``MAX_JSON_BYTES``."""
        from bridge.wire.fields import MAX_JSON_BYTES

        payload = ev.item.payload
        size = 0 if payload is None else len(payload)
        if size > MAX_JSON_BYTES:
            exc = CodecError("too_large", f"payload of {size} bytes exceeds the limit of {MAX_JSON_BYTES}")
            reject(self.counters, ev.kind, exc)
            if ev.kind == "plan":
                self.counters.incr("plan.queries")
                reply_error(self.counters, ev.item, f"bad plan request: {exc}")
            return
        if self.events.qsize() < self.max_events:
            self.events.put(ev)
            return
        self.counters.incr("events.dropped_overflow")
        if ev.kind == "plan":
            reply_error(self.counters, ev.item, "planner overloaded: too many inputs waiting")

    def drain(self) -> None:
        """At shutdown: every plan query still queued is answered with an error."""
        while True:
            try:
                ev = self.events.get_nowait()
            except queue.Empty:
                return
            if ev.kind == "plan":
                reply_error(self.counters, ev.item, "planner shutting down")
