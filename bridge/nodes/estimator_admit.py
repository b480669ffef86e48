"""The estimator service's first stage after the inbox: decode a sample, check its frame, count refusals.

``Refusals`` is how every stage refuses an input: a counter by reason (in total and per target) and a
rate-limited log line, nothing else. ``Admission`` turns a queued sample into ``(target id, message)``
or refuses it (``too_large``, the codec's reasons, ``wrong_frame``), and does the seq bookkeeping of a
fix the inbox displaced under overload (it is counted ``dropped_oldest`` and never mistaken for one the
network lost).
"""

from __future__ import annotations

import logging
from typing import Any

from bridge.errors import CodecError
from bridge.nodes.counters import Counters
from bridge.nodes.estimator_inbox import Position
from bridge.nodes.estimator_tracks import TargetCounters, TrackBook
from bridge.nodes.log_limit import RateLimitedLog
from bridge.wire import codecs
from bridge.wire.keys import Keys
from bridge.wire.pose import decode_pose
from estimator.sequence import SeqVerdict
from estimator.track import Track

log = logging.getLogger("bridge.nodes.estimator")


class Refusals:
    """Counters and rate-limited log lines of refused inputs and internal errors."""

    def __init__(self, counters: Counters, per_target: TargetCounters, rlog: RateLimitedLog) -> None:
        self.counters = counters
        self.per_target = per_target
        self.rlog = rlog

    def reject(self, key: str, target_id: str | None, reason: str, message: str) -> None:
        self.counters.reject(reason)
        if target_id is not None:
            self.per_target.reject(target_id, reason)
        self.rlog.warning(reason, "estimator: rejected position on %.120s (%s): %s", key, reason, message)

    def codec(self, key: str, target_id: str | None, exc: CodecError) -> None:
        self.reject(key, target_id, exc.reason, str(exc).removeprefix(f"{exc.reason}: "))

    def internal(self, exc: BaseException, kind: str) -> None:
        """Whatever one input did, the service keeps serving the others: one line and a counter."""
        self.counters.incr("internal_error")
        self.rlog.warning(
            "internal_error",
            "estimator: unexpected %s handling a %s: %s",
            type(exc).__name__,
            kind,
            " ".join(str(exc).split())[:200],
        )
        log.debug("estimator: traceback of the internal error", exc_info=True)


class Admission:
    """Decode and frame check (refused inputs are counted), seq bookkeeping against a target's track."""

    def __init__(self, keys: Keys, frame: str, tracks: TrackBook, refusals: Refusals) -> None:
        self.keys = keys
        self.frame = frame
        self.tracks = tracks
        self.refusals = refusals
        self.counters = refusals.counters

    def decode(self, item: Position) -> tuple[str, Any]:
        """``(target id, PositionMsg)``, or a ``PoseMsg`` for a pose sample; raises ``CodecError``."""
        target_id = self.keys.parse_target(item.key)
        if item.payload is None:
            raise CodecError("too_large", f"payload exceeds the limit of {codecs.MAX_JSON_BYTES} bytes")
        if item.kind == "pose":
            return target_id, decode_pose(item.payload, item.encoding)
        return target_id, codecs.decode_position(item.payload, item.encoding)

    def admit(self, item: Position) -> tuple[str, Any] | None:
        """Decode a fix or pose sample and check its frame; None (refused, counted) when either fails."""
        try:
            target_id, msg = self.decode(item)
        except CodecError as exc:
            self.refusals.codec(item.key, None, exc)
            return None
        self.refusals.per_target.incr(target_id, "received")
        if msg.frame != self.frame:
            message = f"frame {msg.frame!r}, this estimator works in {self.frame!r}"
            self.refusals.reject(item.key, target_id, "wrong_frame", message)
            return None
        return target_id, msg

    def seq(self, track: Track, item: Position, msg: Any) -> SeqVerdict:
        """Record the sample's seq on ``track`` and count a gap it opened or closed."""
        before = track.seqs.missed
        verdict = track.check_seq(item.source or item.key, msg.seq, anonymous=item.source is None)
        self.count_gaps(track, before)
        return verdict

    def count_gaps(self, track: Track, missed_before: int) -> None:
        if track.seqs.missed != missed_before:  # a gap opened (+) or a late fix filled one (-)
            self.counters.incr("missed", track.seqs.missed - missed_before)

    def bookkeep(self, item: Position) -> None:
        """A fix the inbox displaced to make room: seq bookkeeping and counters only."""
        self.counters.incr("received")
        self.counters.incr("dropped_oldest")
        try:
            target_id, msg = self.decode(item)
        except CodecError as exc:
            self.counters.reject(exc.reason)
            return
        self.refusals.per_target.incr(target_id, "received")
        self.refusals.per_target.incr(target_id, "dropped_oldest")
        target = self.tracks.get(target_id)
        if target is not None:
            self.seq(target.track, item, msg)
