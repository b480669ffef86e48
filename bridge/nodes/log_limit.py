"""Rate-limited warnings: a flood of bad input must not become a flood of log lines.

Per reason, the first ``burst`` lines of each ``period_s`` window are logged; the rest are only counted,
and the next line of that reason (or ``flush``) says how many were suppressed. The caller's counters
still count every rejection; this only bounds what reaches the log.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field


@dataclass
class _Window:
    start: float
    logged: int = 0
    suppressed: int = 0


@dataclass
class RateLimitedLog:
    """``warning(reason, msg, *args)`` logs at most ``burst`` lines per reason per ``period_s``."""

    logger: logging.Logger
    period_s: float = 10.0
    burst: int = 5
    _windows: dict[str, _Window] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        if not (self.period_s > 0.0 and self.burst >= 1):
            raise ValueError(f"period_s must be > 0 and burst >= 1, got {self.period_s!r}, {self.burst!r}")

    def warning(self, reason: str, msg: str, *args: object) -> bool:
        """Log ``msg % args`` unless ``reason`` is over its budget; True if the line was logged."""
        now = time.monotonic()
        with self._lock:
            w = self._windows.get(reason)
            suppressed = 0
            if w is None or now - w.start >= self.period_s:
                suppressed = 0 if w is None else w.suppressed
                w = self._windows[reason] = _Window(start=now)
                if len(self._windows) > 256:  # reasons are a small fixed set; keep it bounded anyway
                    oldest = min(self._windows, key=lambda r: self._windows[r].start)
                    self._windows.pop(oldest)
            if w.logged >= self.burst:
                w.suppressed += 1
                return False
            w.logged += 1
        if suppressed:
            self.logger.warning("(%d more %s rejections were not logged)", suppressed, reason)
        self.logger.warning(msg, *args)
        return True

    def flush(self) -> None:
        """Log the suppressed counts still pending (e.g. at shutdown)."""
        with self._lock:
            pending = {r: w.suppressed for r, w in self._windows.items() if w.suppressed}
            self._windows.clear()
        for reason, n in sorted(pending.items()):
            self.logger.warning("(%d more %s rejections were not logged)", n, reason)
