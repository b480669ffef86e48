"""How much history a source keeps for late joiners, in samples (both ends of the position key use it).

A source's advanced publisher caches its recent fixes; the estimator's advanced subscriber asks for at
most ``MAX_CACHE_SAMPLES`` of them per source (without a bound a history query returns only each
source's last sample).
"""

from __future__ import annotations

import math

#: Bounds of the cache, in samples (~100-200 bytes each as JSON).
MIN_CACHE_SAMPLES = 1000
MAX_CACHE_SAMPLES = 200_000


def cache_samples(rate_hz: float | None, cache_s: float = 10.0) -> int:
    """Samples to cache for ``cache_s`` seconds at ``rate_hz`` (None: unknown, the maximum)."""
    if rate_hz is None or not math.isfinite(rate_hz) or rate_hz <= 0:
        return MAX_CACHE_SAMPLES
    return int(min(MAX_CACHE_SAMPLES, max(MIN_CACHE_SAMPLES, math.ceil(rate_hz * cache_s))))
