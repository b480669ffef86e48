"""The estimator service's inbox: what zenoh callbacks hand to the work loop, bounded.

Fixes wait in a bounded queue; when it is full the **oldest** queued fix makes room (under overload the
service keeps the newest fixes, so its beliefs stay current). A displaced fix is not thrown away blind:
it goes to a small side queue that the loop only decodes for its bookkeeping (seq, counters), so a fix
the service dropped itself is counted ``dropped_oldest`` and never mistaken for one the network lost.
Only when even that side queue is full is a fix dropped undecoded (``dropped_undecoded``).
``belief/at`` queries have their own bounded queue and go first (each is one cheap prediction); a query
that finds it full is refused by the caller.

``take_more`` lets the loop coalesce a backlog: after taking one position fix it takes the other queued
fixes of the same key, in their order, up to a pose of that key (a pose is always answered by its own
belief) or a limit.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Position:
    """A position (or, ``kind == "pose"``, a map-pose) sample as received: key, payload (None: over the
    size limit, not copied), encoding, and the publisher's zenoh source id (None when it carries none)."""

    key: str
    payload: bytes | None
    encoding: str
    source: str | None
    kind: str = "position"


class Inbox:
    """Thread-safe: callbacks ``put_*``, the loop ``get``."""

    def __init__(self, max_fixes: int, max_queries: int, max_displaced: int | None = None) -> None:
        if max_fixes < 1 or max_queries < 1:
            raise ValueError("inbox bounds must be >= 1")
        self.max_fixes = max_fixes
        self.max_queries = max_queries
        self.max_displaced = 16 * max_fixes if max_displaced is None else max_displaced
        self._fixes: deque[Position] = deque()
        self._displaced: deque[Position] = deque()
        self._queries: deque[Any] = deque()
        self._cond = threading.Condition()
        self.undecoded = 0  # fixes dropped without even bookkeeping (read by the loop for its counters)

    def put_fix(self, item: Position) -> None:
        with self._cond:
            if len(self._fixes) >= self.max_fixes:
                oldest = self._fixes.popleft()
                if len(self._displaced) >= self.max_displaced:
                    self.undecoded += 1
                else:
                    self._displaced.append(oldest)
            self._fixes.append(item)
            self._cond.notify()

    def put_query(self, query: Any) -> bool:
        """False (nothing queued) when the query queue is full."""
        with self._cond:
            if len(self._queries) >= self.max_queries:
                return False
            self._queries.append(query)
            self._cond.notify()
            return True

    def get(self, timeout_s: float) -> tuple[str, Any] | None:
        """``("query", q)``, ``("displaced", fix)`` or ``("fix", fix)``; None after ``timeout_s``."""
        with self._cond:
            if not (self._queries or self._displaced or self._fixes):
                self._cond.wait(timeout_s)
            if self._queries:
                return "query", self._queries.popleft()
            if self._displaced:
                return "displaced", self._displaced.popleft()
            if self._fixes:
                return "fix", self._fixes.popleft()
            return None

    def take_more(self, key: str, limit: int) -> list[Position]:
        """Remove and return up to ``limit`` queued position fixes on ``key`` (oldest first), stopping at
        the first queued pose on ``key``; the other keys' fixes keep their order."""
        with self._cond:
            if limit < 1 or not self._fixes:
                return []
            taken: list[Position] = []
            kept: deque[Position] = deque()
            rest = iter(self._fixes)
            for item in rest:
                if item.key != key:
                    kept.append(item)
                    continue
                if item.kind != "position":
                    kept.append(item)
                    kept.extend(rest)
                    break
                taken.append(item)
                if len(taken) >= limit:
                    kept.extend(rest)
                    break
            if taken:
                self._fixes = kept
            return taken

    def take_undecoded(self) -> int:
        with self._cond:
            n, self.undecoded = self.undecoded, 0
            return n

    def drain(self) -> tuple[list[Any], int]:
        """Everything still queued: ``(queries, number of fixes)`` (at shutdown)."""
        with self._cond:
            queries = list(self._queries)
            n = len(self._fixes) + len(self._displaced)
            self._queries.clear()
            self._fixes.clear()
            self._displaced.clear()
            return queries, n

    def __len__(self) -> int:
        with self._cond:
            return len(self._fixes)
