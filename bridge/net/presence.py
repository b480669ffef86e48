"""Liveliness of services (``alive/{node}/*``) and small waiting helpers shared by the Zenoh clients."""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError
from bridge.wire.keys import Keys

if TYPE_CHECKING:
    import zenoh


class Presence:
    """Liveliness of one kind of node (``alive/{node}/*``): alive now, and a generation counter that
    increases whenever a node appears, so callers can tell a restarted service from the same one."""

    def __init__(self, session: zenoh.Session, keys: Keys, node: str) -> None:
        import zenoh

        self.node = node
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._alive: set[str] = set()
        self.generation = 0
        self._put_kind = zenoh.SampleKind.PUT
        self._sub = session.liveliness().declare_subscriber(
            keys.alive(node, "*"), self._on_sample, history=True
        )
        # The history arrives asynchronously; asking once synchronously makes ``alive`` and
        # ``generation`` settled when the constructor returns (a key already seen does not count twice).
        for reply in session.liveliness().get(keys.alive(node, "*"), timeout=1.0):
            if reply.ok is not None:
                self._on_sample(reply.ok)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Callback: only record and notify.
        with self._cond:
            key = str(sample.key_expr)
            if sample.kind == self._put_kind:
                if key not in self._alive:
                    self.generation += 1
                self._alive.add(key)
            else:
                self._alive.discard(key)
            self._cond.notify_all()

    @property
    def alive(self) -> bool:
        with self._lock:
            return bool(self._alive)

    def wait_alive(self, timeout_s: float) -> bool:
        """True once at least one node of this kind is alive (False after ``timeout_s``)."""
        with self._cond:
            return self._cond.wait_for(lambda: bool(self._alive), timeout=timeout_s)

    def close(self) -> None:
        self._sub.undeclare()


def error_text(payload: bytes) -> str:
    from bridge.wire.codecs import decode_error

    try:
        return decode_error(payload)[:200]
    except CodecError:
        return payload.decode("utf-8", "replace")[:200]


def wait_matched(publisher: Any, timeout_s: float, stop: threading.Event | None = None) -> bool:
    """Wait until a subscriber matches ``publisher`` (True), or ``timeout_s`` passes or ``stop`` is set
    (False). Samples put before a match are lost, so a source waits for this before its first one."""

    def matched() -> bool:
        # ``matching_status`` is a MatchingStatus object (always truthy); its ``matching`` is the answer.
        return bool(publisher.matching_status.matching)

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if matched():
            return True
        if stop is not None and stop.is_set():
            return False
        time.sleep(0.01)
    return matched()
