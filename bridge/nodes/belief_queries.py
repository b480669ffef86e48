"""``belief/at`` queries of the planner service, answered off its event loop.

``ask`` sends the query and returns at once; zenoh calls back from its own threads, and the callbacks
only collect the reply bytes and, when the query is finished (last reply or timeout), hand them to
the loop's queue. The loop decodes them (``on_done``) and reads ``result`` on its next pass, so no
other input waits while the estimator answers.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from bridge.errors import BridgeError, CodecError
from bridge.net.presence import error_text
from bridge.nodes.counters import Counters
from bridge.wire.keys import Keys

if TYPE_CHECKING:
    import zenoh

    from estimator.belief import Belief

log = logging.getLogger(__name__)

#: A query whose completion never came back is given up this long after its zenoh timeout.
_GRACE_S = 0.5

Answer = tuple["Belief | None", str]  # (belief, "") or (None, reason)
Replies = list[tuple[bool, bytes]]  # (ok, payload) per reply, in arrival order


class BeliefQueries:
    """Queries in flight by id; ``put(qid, replies)`` must hand a finished query to the loop's queue."""

    def __init__(
        self, keys: Keys, timeout_s: float, counters: Counters, put: Callable[[int, Replies], None]
    ) -> None:
        self.keys = keys
        self.timeout_s = timeout_s
        self.counters = counters
        self._put = put
        self._next_id = 0
        self._in_flight: dict[int, tuple[str, float, float]] = {}  # qid -> (target, t_s, deadline)
        self._answers: dict[int, Answer] = {}

    def ask(self, session: zenoh.Session, target_id: str, t_s: float) -> int:
        """Send ``belief/at?t=t_s`` for ``target_id``; returns the id to read the answer with."""
        import zenoh

        qid = self._next_id
        self._next_id += 1
        self._in_flight[qid] = (target_id, t_s, time.monotonic() + self.timeout_s + _GRACE_S)
        replies: Replies = []

        def on_reply(reply: Any) -> None:  # zenoh thread: copy the bytes, nothing else
            if reply.ok is not None:
                replies.append((True, reply.ok.payload.to_bytes()))
            elif reply.err is not None:
                replies.append((False, reply.err.payload.to_bytes()))

        def on_done() -> None:  # zenoh thread: the query is finished; hand it to the loop
            self._put(qid, replies)

        selector = f"{self.keys.belief_at(target_id)}?t={t_s!r}"
        try:
            session.get(selector, zenoh.handlers.Callback(on_reply, on_done), timeout=self.timeout_s)
        except zenoh.ZError as exc:
            self._finish(qid, None, f"query not sent: {exc}")
        return qid

    def on_done(self, qid: int, replies: Replies) -> None:
        """Loop thread: decode a finished query (the first good belief wins; else the last error)."""
        from bridge.wire.codecs import decode_belief_single

        if qid not in self._in_flight:
            return  # given up or forgotten already
        reason = "no reply"
        for ok, payload in replies:
            if not ok:
                reason = "estimator error: " + error_text(payload)
                continue
            try:
                self._finish(qid, decode_belief_single(payload), "")
                return
            except (CodecError, BridgeError) as exc:
                reason = f"bad belief reply: {exc}"
        self._finish(qid, None, reason)

    def result(self, qid: int) -> Answer | None:
        """The answer of query ``qid``, or None while it is still in flight (bounded by its deadline)."""
        pending = self._in_flight.get(qid)
        if pending is not None and time.monotonic() > pending[2]:
            self._finish(qid, None, "no reply")
        return self._answers.pop(qid, None) if qid not in self._in_flight else None

    def forget(self, qid: int | None) -> None:
        """Drop a query whose answer is no longer needed (its completion, if it comes, is ignored)."""
        if qid is not None:
            self._in_flight.pop(qid, None)
            self._answers.pop(qid, None)

    def age(self, qid: int, now: float) -> float | None:
        """Seconds since query ``qid`` was asked, None once it is answered or forgotten."""
        entry = self._in_flight.get(qid)
        return None if entry is None else now - (entry[2] - self.timeout_s - _GRACE_S)

    @property
    def in_flight(self) -> int:
        return len(self._in_flight)

    def _finish(self, qid: int, belief: Belief | None, reason: str) -> None:
        target_id, t_s, _ = self._in_flight.pop(qid)
        self._answers[qid] = (belief, reason)
        if belief is not None:
            self.counters.incr("belief.queries_ok")
        else:
            self.counters.incr("belief.queries_failed")
            log.info("planner: belief of %s at t=%r unavailable: %s", target_id, t_s, reason)
