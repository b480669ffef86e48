"""Helpers of the bridge tests that talk to a real estimator node over a real session."""

from __future__ import annotations

import queue
from typing import Any

import zenoh

from bridge.net.presence import wait_matched
from bridge.wire import codecs
from bridge.wire.keys import Keys


class BeliefStream:
    """Subscribes to every belief (or odom) of a prefix and hands decoded messages out in order."""

    def __init__(self, session: Any, keys: Keys, leaf: str = "belief") -> None:
        self.raw: queue.Queue[tuple[str, bytes]] = queue.Queue()
        key = keys.belief("*") if leaf == "belief" else keys.odom("*")
        self.sub = session.declare_subscriber(
            key, lambda s: self.raw.put((str(s.key_expr), s.payload.to_bytes()))
        )

    def next(self, timeout: float = 5.0) -> codecs.BeliefMsg:
        return codecs.decode_belief(self.raw.get(timeout=timeout)[1])

    def next_raw(self, timeout: float = 5.0) -> tuple[str, bytes]:
        return self.raw.get(timeout=timeout)

    def assert_empty(self, wait_s: float = 0.3) -> None:
        """Nothing else arrives within ``wait_s`` (only used to show that no belief follows a rejection)."""
        try:
            key, _ = self.raw.get(timeout=wait_s)
        except queue.Empty:
            return
        raise AssertionError(f"unexpected message on {key}")


def position_publisher(session: Any, keys: Keys, target_id: str, timeout_s: float = 5.0) -> Any:
    """A blocking-congestion publisher that already sees the estimator's subscriber."""
    pub = session.declare_publisher(
        keys.position(target_id), congestion_control=zenoh.CongestionControl.BLOCK
    )
    assert wait_matched(pub, timeout_s), "the estimator's position subscriber never matched"
    return pub


def put_position(pub: Any, msg: codecs.PositionMsg, cdr: bool = False) -> None:
    if cdr:
        pub.put(codecs.encode_position_cdr(msg), encoding=codecs.POSITION_CDR_ENCODING)
    else:
        pub.put(codecs.encode_position(msg), encoding=codecs.POSITION_JSON_ENCODING)


def query(session: Any, selector: str, timeout_s: float = 5.0) -> list[tuple[bool, bytes]]:
    """Every reply of a query as ``(ok, payload)``."""
    out = []
    for reply in session.get(selector, timeout=timeout_s):
        if reply.ok is not None:
            out.append((True, reply.ok.payload.to_bytes()))
        else:
            out.append((False, reply.err.payload.to_bytes()))
    return out
