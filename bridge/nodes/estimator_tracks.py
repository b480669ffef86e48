"""The estimator service's per-target state: a core track plus what the service keeps around it.

A ``Target`` is one target's ``estimator.track.Track`` (its smoother, the seq bookkeeping of its
sources, the streaks of refused fixes that may restart it, the last accepted fixes to rebuild it from)
with its publishers, the beliefs published so far and when it was last active. ``TrackBook`` holds the
targets under a cap: a new target may evict only one idle for longer than ``timeout_s`` (the least
recently active first), never one that is active, so a burst of new ids cannot push out a live track.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass
from typing import Any

from estimator import Smoother
from estimator.track import Track


@dataclass
class Target:
    target_id: str
    track: Track
    publisher_belief: Any
    publisher_odom: Any
    last_active: float
    seq: int = 0  # beliefs published = fixes accepted
    last_published_t: float = float("-inf")

    @property
    def smoother(self) -> Smoother:
        """The target's smoother (a target exists only once its first fix was accepted)."""
        assert self.track.smoother is not None
        return self.track.smoother


class TrackBook:
    """The tracks by target id, in order of last activity; a cap that evicts idle tracks only."""

    def __init__(self, max_targets: int, timeout_s: float) -> None:
        self.max_targets = max_targets
        self.timeout_s = timeout_s
        self._tracks: OrderedDict[str, Target] = OrderedDict()
        self.ids: tuple[str, ...] = ()  # immutable snapshot for readers on other threads

    def get(self, target_id: str) -> Target | None:
        return self._tracks.get(target_id)

    def __len__(self) -> int:
        return len(self._tracks)

    def values(self) -> list[Target]:
        return list(self._tracks.values())

    def touch(self, track: Target, now: float | None = None) -> None:
        """``track`` just accepted a fix: it is the most recently active."""
        track.last_active = time.monotonic() if now is None else now
        self._tracks.move_to_end(track.target_id)

    def idle_victim(self, now: float | None = None) -> str | None:
        """The id to evict to make room (the least recently active idle track), or None if every track
        is still active; never called while there is room."""
        now = time.monotonic() if now is None else now
        oldest = next(iter(self._tracks.values()), None)  # ordered by activity: the first is the oldest
        if oldest is not None and now - oldest.last_active > self.timeout_s:
            return oldest.target_id
        return None

    def add(self, track: Target) -> None:
        self._tracks[track.target_id] = track
        self.ids = tuple(self._tracks)

    def pop(self, target_id: str) -> Target | None:
        track = self._tracks.pop(target_id, None)
        self.ids = tuple(self._tracks)
        return track

    def replace(self, track: Target) -> None:
        """Put ``track`` in place of the one with its id, as the most recently active."""
        self._tracks[track.target_id] = track
        self._tracks.move_to_end(track.target_id)
        self.ids = tuple(self._tracks)


class TargetCounters:
    """Per-target counts (received, accepted, rejected by reason) for the status payload, bounded:
    beyond ``max_targets`` ids the least recently counted one is forgotten."""

    def __init__(self, max_targets: int) -> None:
        self.max_targets = max_targets
        self._counts: OrderedDict[str, Counter[str]] = OrderedDict()
        self._lock = threading.Lock()

    def incr(self, target_id: str, name: str) -> None:
        with self._lock:
            self._incr(target_id, name)

    def _incr(self, target_id: str, name: str) -> None:
        c = self._counts.get(target_id)
        if c is None:
            c = self._counts[target_id] = Counter()
            while len(self._counts) > self.max_targets:
                self._counts.popitem(last=False)
        else:
            self._counts.move_to_end(target_id)
        c[name] += 1

    def reject(self, target_id: str, reason: str) -> None:
        with self._lock:
            self._incr(target_id, "rejected")
            self._incr(target_id, f"rejected.{reason}")

    def get(self, target_id: str) -> dict[str, int]:
        with self._lock:
            return dict(self._counts.get(target_id, {}))

    def snapshot(self, last: int = 64) -> dict[str, dict[str, int]]:
        """The ``last`` most recently counted targets."""
        with self._lock:
            items = list(self._counts.items())[-last:]
            return {tid: dict(c) for tid, c in items}
