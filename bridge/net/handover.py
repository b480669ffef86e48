"""A zenoh callback that only hands a sample over to a bounded queue (the loop that owns it does the work)."""

from __future__ import annotations

import queue
from collections.abc import Callable, MutableMapping
from typing import Any


def hand_over(
    inbox: queue.Queue[tuple[str, str, Any]], counters: MutableMapping[str, int], kind: str
) -> Callable[[Any], None]:
    """``on_sample(s)`` that puts ``(kind, key expression, payload bytes)`` on ``inbox``; when it is full
    the sample is dropped and counted as ``dropped_overflow``."""

    def on_sample(s: Any) -> None:  # zenoh thread: hand over only
        try:
            inbox.put_nowait((kind, str(s.key_expr), s.payload.to_bytes()))
        except queue.Full:
            counters["dropped_overflow"] += 1

    return on_sample
