"""Thread-safe status counters of a service node, with a JSON snapshot for its status key.

Names are flat strings. By convention ``received``, ``accepted`` and ``rejected`` count inputs and
``rejected.<reason>`` breaks rejections down by the ``CodecError.reason`` / estimator error slug, e.g.
``{"received": 12, "accepted": 10, "rejected": 2, "rejected.non_finite": 1, "rejected.time_order": 1}``.
"""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from typing import Any


class Counters:
    """Counters shared by a node's callbacks and its work loop (every method takes the lock)."""

    def __init__(self, node: str, node_id: str) -> None:
        self.node = node
        self.node_id = node_id
        self._lock = threading.Lock()
        self._counts: Counter[str] = Counter()
        self._t0 = time.monotonic()

    def incr(self, name: str, n: int = 1) -> None:
        """Add ``n`` to counter ``name``."""
        with self._lock:
            self._counts[name] += n

    def reject(self, reason: str, prefix: str = "") -> None:
        """Count one rejected input: ``{prefix}rejected`` and ``{prefix}rejected.{reason}``."""
        with self._lock:
            self._counts[f"{prefix}rejected"] += 1
            self._counts[f"{prefix}rejected.{reason}"] += 1

    def __getitem__(self, name: str) -> int:
        with self._lock:
            return self._counts[name]

    def as_dict(self) -> dict[str, int]:
        """A copy of every counter."""
        with self._lock:
            return dict(self._counts)

    def rejected_by_reason(self, prefix: str = "") -> dict[str, int]:
        """``{reason: count}`` of the rejections counted with ``prefix``."""
        head = f"{prefix}rejected."
        return {k[len(head) :]: v for k, v in self.as_dict().items() if k.startswith(head)}

    def snapshot(self, **extra: Any) -> dict[str, Any]:
        """``{"node", "node_id", "uptime_s", "counters", **extra}`` (JSON-able)."""
        return {
            "node": self.node,
            "node_id": self.node_id,
            "uptime_s": round(time.monotonic() - self._t0, 3),
            "counters": self.as_dict(),
            **extra,
        }

    def to_json(self, **extra: Any) -> bytes:
        """The snapshot as UTF-8 JSON (the payload published on the node's status key)."""
        return json.dumps(self.snapshot(**extra), sort_keys=True, separators=(",", ":")).encode("utf-8")
