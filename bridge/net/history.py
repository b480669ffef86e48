"""Cache and history bounds of zenoh's advanced pub/sub, shared by both ends.

A position source caches its last fixes (``bridge.clients.position_source``) and the estimator asks for
them with a history query (``bridge.nodes.estimator``): the subscriber's ``max_samples`` must cover the
largest cache a source keeps, or a history query returns only part of it.
"""

from __future__ import annotations

import math

#: Bounds of a source's cache, in samples (~100-200 bytes each as JSON).
MIN_CACHE_SAMPLES = 1000
MAX_CACHE_SAMPLES = 200_000


def cache_samples(rate_hz: float | None, cache_s: float = 10.0) -> int:
    """Samples to cache for ``cache_s`` seconds at ``rate_hz`` (None: unknown, the maximum)."""
    if rate_hz is None or not math.isfinite(rate_hz) or rate_hz <= 0:
        return MAX_CACHE_SAMPLES
    return int(min(MAX_CACHE_SAMPLES, max(MIN_CACHE_SAMPLES, math.ceil(rate_hz * cache_s))))
