"""Why a replay into services that already saw it fails: their duplicate counters, read from status.

A recording replayed twice into the same estimator and planner carries the same sequence numbers, so
the estimator refuses its fixes (``rejected.duplicate``; older than the track: ``rejected.time_order``)
and the planner its depth frames (``depth.rejected.duplicate``); beliefs and plans then differ from
the recording. ``SeenWatch`` reads the services' status during the replay and tells how many were
refused that way, with the fix (fresh services).
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

from bridge.wire.keys import Keys

#: (node, counter) pairs that count inputs refused as already seen
SEEN_COUNTERS = (
    ("estimator", "rejected.duplicate"),
    ("estimator", "rejected.time_order"),
    ("planner", "depth.rejected.duplicate"),
)


class SeenWatch:
    """Follows the estimators' and planners' status; ``lines()`` says what they refused as already seen."""

    def __init__(self, session: Any, keys: Keys) -> None:
        self._lock = threading.Lock()
        self._first: dict[tuple[str, str], dict[str, int]] = {}
        self._last: dict[tuple[str, str], dict[str, int]] = {}
        self._subs = [
            session.declare_subscriber(keys.status(node, "*"), self._on_status)
            for node in ("estimator", "planner")
        ]

    def _on_status(self, sample: Any) -> None:
        try:
            doc = json.loads(sample.payload.to_bytes())
            who = (str(doc["node"]), str(doc["node_id"]))
            counters = {str(k): int(v) for k, v in dict(doc["counters"]).items()}
        except (ValueError, KeyError, TypeError):
            return  # not a status this watch can read: nothing to explain from it
        with self._lock:
            self._first.setdefault(who, counters)
            self._last[who] = counters

    def settle(self, wait_s: float = 1.5) -> None:
        """Wait ``wait_s`` so each service publishes a status taken after the replay (they do every ~1 s)."""
        time.sleep(wait_s)

    def refused(self) -> dict[tuple[str, str], dict[str, int]]:
        """``{(node, node_id): {counter: refused during this replay}}`` (only nonzero counts)."""
        out: dict[tuple[str, str], dict[str, int]] = {}
        with self._lock:
            for who, last in self._last.items():
                first = self._first.get(who, {})
                counts = {
                    name: last.get(name, 0) - (0 if first is last else first.get(name, 0))
                    for node, name in SEEN_COUNTERS
                    if node == who[0]
                }
                counts = {k: v for k, v in counts.items() if v > 0}
                if counts:
                    out[who] = counts
        return out

    def lines(self) -> list[str]:
        """One line per service that refused inputs as already seen, then the hint (empty: none did)."""
        refused = self.refused()
        out = [
            f"{node} {node_id} refused as already seen: "
            + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
            for (node, node_id), counts in sorted(refused.items())
        ]
        if out:
            out.append(
                "these services saw this recording before (same sequence numbers): replay into freshly "
                "started services, or under another --prefix"
            )
        return out

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
