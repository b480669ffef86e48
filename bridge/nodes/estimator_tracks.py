"""The estimator service's per-target state and the decisions it makes about one fix.

A ``Track`` is one target's smoother plus what the service needs around it: its publishers, the seq
bookkeeping of its sources, the streaks of refused fixes that may restart it, the last accepted fixes
(to rebuild it if a commit ever fails half-way) and when it was last active. ``TrackBook`` holds the
tracks under a cap: a new target may evict only a track idle for longer than ``timeout_s`` (the least
recently active first), never one that is active, so a burst of new ids cannot push out a live track.

``judge`` decides what to do with a validated fix on an existing track, without changing the smoother:

- more than ``max_time_jump_s`` from the track's latest fix (either way): refused ``time_jump``;
- outside the chi-square gate of the belief propagated to its time: refused ``outlier``;
- the posterior of the dry-run update would not be finite: refused ``numeric``;
- ``restart_after`` refused fixes in a row (jumps, or gated fixes) that agree with each other restart
  the track from them (a source whose clock really jumped, or a target really re-acquired elsewhere),
  so no target stays frozen; a fix that passes ends the streak.
"""

from __future__ import annotations

import threading
import time
from collections import Counter, OrderedDict, deque
from dataclasses import dataclass, field
from typing import Any

from bridge.nodes.estimator_checks import Fix, consistent, innovation
from bridge.nodes.seq_tracker import SeqTracker
from estimator import Smoother


@dataclass(frozen=True)
class Policy:
    """The thresholds ``judge`` applies (``gate`` None: no outlier gate)."""

    max_time_jump_s: float = 60.0
    gate: float | None = 18.420680743952367  # chi-square 2 dof, p = 0.9999
    restart_after: int = 3
    q_c: float = 0.01
    init_pos_var: float = 1.0
    init_vel_var: float = 1.0


@dataclass
class Track:
    target_id: str
    smoother: Smoother
    publisher_belief: Any
    publisher_odom: Any
    last_active: float
    seq: int = 0  # beliefs published = fixes accepted
    last_published_t: float = float("-inf")
    seqs: SeqTracker = field(default_factory=SeqTracker)
    jumped: list[Fix] = field(default_factory=list)
    gated: list[Fix] = field(default_factory=list)
    recent: deque[Fix] = field(default_factory=lambda: deque(maxlen=64))


@dataclass(frozen=True)
class Verdict:
    """``accept``, ``restart`` (with the fixes to start from) or ``reject`` (with a reason and a line)."""

    action: str
    reason: str = ""
    message: str = ""
    fixes: tuple[Fix, ...] = ()


def judge(track: Track, fix: Fix, policy: Policy) -> Verdict:
    """What to do with ``fix`` on ``track`` (updates only the refused-fix streaks)."""
    latest = track.smoother.latest
    assert latest is not None  # a track exists only after its first accepted fix
    dt = fix.t - latest.t
    if abs(dt) > policy.max_time_jump_s:
        track.gated.clear()
        track.jumped = _streak(track.jumped, fix, policy)
        if len(track.jumped) >= policy.restart_after:
            fixes, track.jumped = tuple(track.jumped), []
            return Verdict("restart", "time_jump", fixes=fixes)
        side = "after" if dt > 0 else "before"
        return Verdict(
            "reject",
            "time_jump",
            f"t={fix.t!r} is {abs(dt):.6g} s {side} the track's latest fix (t={latest.t!r}); the limit is "
            f"{policy.max_time_jump_s:g} s ({len(track.jumped)} of {policy.restart_after} to restart)",
        )
    track.jumped.clear()
    inn = innovation(latest.mean, latest.cov, latest.t, policy.q_c, fix)
    if not inn.posterior_ok:
        return Verdict("reject", "numeric", f"the update with the fix at t={fix.t!r} would not be finite")
    if policy.gate is not None and not inn.d2 <= policy.gate:
        track.gated = _streak(track.gated, fix, policy)
        if len(track.gated) >= policy.restart_after:
            fixes, track.gated = tuple(track.gated), []
            return Verdict("restart", "outlier", fixes=fixes)
        return Verdict(
            "reject",
            "outlier",
            f"fix ({fix.z[0]:.6g}, {fix.z[1]:.6g}) at t={fix.t!r} is outside the gate (d2 = {inn.d2:.4g} > "
            f"{policy.gate:.4g}; {len(track.gated)} of {policy.restart_after} to restart)",
        )
    track.gated.clear()
    return Verdict("accept")


def _streak(streak: list[Fix], fix: Fix, policy: Policy) -> list[Fix]:
    """``streak + [fix]`` if those agree with each other, else ``[fix]`` alone."""
    cands = [*streak, fix]
    gate = policy.gate if policy.gate is not None else float("inf")
    ok = consistent(
        cands,
        q_c=policy.q_c,
        init_pos_var=policy.init_pos_var,
        init_vel_var=policy.init_vel_var,
        threshold=gate,
        max_gap_s=policy.max_time_jump_s,
    )
    return cands if ok else [fix]


class TrackBook:
    """The tracks by target id, in order of last activity; a cap that evicts idle tracks only."""

    def __init__(self, max_targets: int, timeout_s: float) -> None:
        self.max_targets = max_targets
        self.timeout_s = timeout_s
        self._tracks: OrderedDict[str, Track] = OrderedDict()
        self.ids: tuple[str, ...] = ()  # immutable snapshot for readers on other threads

    def get(self, target_id: str) -> Track | None:
        return self._tracks.get(target_id)

    def __len__(self) -> int:
        return len(self._tracks)

    def values(self) -> list[Track]:
        return list(self._tracks.values())

    def touch(self, track: Track, now: float | None = None) -> None:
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

    def add(self, track: Track) -> None:
        self._tracks[track.target_id] = track
        self.ids = tuple(self._tracks)

    def pop(self, target_id: str) -> Track | None:
        track = self._tracks.pop(target_id, None)
        self.ids = tuple(self._tracks)
        return track

    def replace(self, track: Track) -> None:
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
