"""A position source's publisher: zenoh's advanced publisher, so the estimator loses no fix.

The publisher keeps a cache of its last fixes (at least ``cache_s`` seconds at the source's rate),
announces itself (publisher detection, so a subscriber that appears later asks for that cache) and
sends a heartbeat with its last sequence number every ``heartbeat_s`` (so a subscriber that was frozen
or cut off notices what it missed and fetches it from the cache). Congestion blocks instead of
dropping. ``wait_matched`` waits (bounded) until a subscriber sees the key: an advanced publisher has
no matching status of its own, so a plain publisher on the same key (which never puts) answers it.

Close order: the advanced publisher, then the probe; the caller closes the session afterwards.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any

from bridge.nodes.presence import wait_matched
from bridge.wire.history import MIN_CACHE_SAMPLES

if TYPE_CHECKING:
    import zenoh


class PositionSource:
    """``put`` fixes on ``key`` through an advanced publisher (see the module docstring)."""

    def __init__(
        self,
        session: zenoh.Session,
        key: str,
        *,
        encoding: str,
        cache_max_samples: int = MIN_CACHE_SAMPLES,
        heartbeat_s: float = 0.1,
    ) -> None:
        import zenoh
        import zenoh.ext as zext

        self.key = key
        self.cache_max_samples = int(cache_max_samples)
        self._pub = zext.declare_advanced_publisher(
            session,
            key,
            encoding=encoding,
            congestion_control=zenoh.CongestionControl.BLOCK,
            cache=zext.CacheConfig(self.cache_max_samples),
            sample_miss_detection=zext.MissDetectionConfig(heartbeat=heartbeat_s, sporadic_heartbeat=None),
            publisher_detection=True,
        )
        self._probe: Any = session.declare_publisher(key)
        self._closed = False

    @property
    def id(self) -> str:
        """``zid/eid`` of the advanced publisher: the source id the estimator keys its seq numbers by."""
        gid = self._pub.id
        return f"{gid.zid}/{gid.eid}"

    def put(self, payload: bytes, **kw: Any) -> None:
        self._pub.put(payload, **kw)

    def matched(self) -> bool:
        return wait_matched(self._probe, 0.0)

    def wait_matched(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """True once a subscriber matches the key; False after ``timeout_s`` or when ``stop`` is set."""
        return wait_matched(self._probe, timeout_s, stop)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._pub.undeclare()
            self._probe.undeclare()
