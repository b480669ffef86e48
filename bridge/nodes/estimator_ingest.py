"""The estimator service's ingest stage: zenoh callbacks hand samples and queries to the bounded inbox.

Callbacks run on zenoh's threads and only copy what the loop needs (``Position``: key, payload,
encoding, the publisher's source id) into the inbox (``estimator_inbox``); every check and every
smoother happens in the loop, one item at a time. ``put`` is where every measurement enters, live or
fetched from a source's cache: anything that feeds the estimator (a recovery of missed fixes included)
goes through it, so it is counted, bounded and checked like a live fix. An oversized payload is not
copied: the loop refuses its None stand-in as ``too_large``.
"""

from __future__ import annotations

import logging
from typing import Any

from bridge.nodes.counters import Counters
from bridge.nodes.estimator_inbox import Inbox, Position
from bridge.nodes.estimator_queries import QueryStage
from bridge.nodes.log_limit import RateLimitedLog
from bridge.wire import codecs

log = logging.getLogger("bridge.nodes.estimator")


def source_of(sample: Any) -> str | None:
    """The publisher of a zenoh sample as ``zid/eid`` (None when the sample carries no source info)."""
    info = sample.source_info
    return None if info is None else f"{info.source_id.zid}/{info.source_id.eid}"


class Ingest:
    """Thread-safe entry of samples and queries (the callbacks of the service's subscribers)."""

    def __init__(self, inbox: Inbox, counters: Counters, rlog: RateLimitedLog, queries: QueryStage) -> None:
        self.inbox = inbox
        self.counters = counters
        self.rlog = rlog
        self.queries = queries

    def put(self, key: str, payload: bytes | None, encoding: str, source: str | None, kind: str) -> None:
        """Queue one measurement (``kind`` ``position`` or ``pose``); the oldest queued makes room."""
        self.inbox.put_fix(Position(key, payload, encoding, source, kind))

    def _sample(self, sample: Any, kind: str) -> None:
        oversized = len(sample.payload) > codecs.MAX_JSON_BYTES
        payload = None if oversized else sample.payload.to_bytes()
        self.put(str(sample.key_expr), payload, str(sample.encoding), source_of(sample), kind)

    def on_position(self, sample: Any) -> None:
        self._sample(sample, "position")

    def on_pose(self, sample: Any) -> None:
        self._sample(sample, "pose")

    def on_query(self, query: Any) -> None:
        if not self.inbox.put_query(query):
            self.counters.reject("overloaded", prefix="queries_")
            self.queries.refuse(query, "overloaded: too many belief/at queries queued")

    def on_miss(self, miss: Any) -> None:
        self.counters.incr("missed_transport", int(miss.nb))
        self.rlog.warning(
            "missed_transport",
            "estimator: %d fix(es) of source %s lost for good (no cache could supply them)",
            int(miss.nb),
            miss.source,
        )
