"""The estimator service's last stage: encode a target's outputs, publish them, keep its bookkeeping.

Every accepted measurement publishes ``.../belief`` (current + one-step predictive belief, naming the
measurement it follows) and the ROS 2 ``.../odom`` mirror, encoded before anything is committed. A
belief is never published older than one already published for its target (``stale_suppressed``).
When a commit fails half-way (``failed``) nothing is published, the failure is one line and
``internal_error``, and the target's track is rebuilt from its last accepted fixes (``track_rebuilt``);
only if even that fails is the target forgotten.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from bridge.nodes.counters import Counters
from bridge.nodes.estimator_tracks import Target, TargetCounters, TrackBook
from bridge.nodes.log_limit import RateLimitedLog
from bridge.wire import codecs
from bridge.wire.keys import Keys
from bridge.wire.ros import stamp_from_seconds
from estimator import Belief, Smoother
from estimator.track import Track

log = logging.getLogger("bridge.nodes.estimator")

#: ``(kind, t, seq)`` of the measurement a belief follows (None: the first of a track).
Ref = tuple[str, float, int | None] | None


def check_stamps(*times_s: float) -> None:
    """``CodecError("out_of_range")`` unless every time fits a ROS 2 stamp (int32 seconds: the Odometry
    output), checked before the smoother moves instead of failing after it."""
    for t in times_s:
        stamp_from_seconds(t)


class Outputs:
    """Publishers per target, encoding and publication (used by the service's loop thread only)."""

    def __init__(
        self,
        keys: Keys,
        frame: str,
        predict_dt_s: float,
        tracks: TrackBook,
        counters: Counters,
        per_target: TargetCounters,
        rlog: RateLimitedLog,
        declare_publisher: Callable[[str], Any],
    ) -> None:
        self.keys = keys
        self.frame = frame
        self.predict_dt_s = predict_dt_s
        self.tracks = tracks
        self.counters = counters
        self.per_target = per_target
        self.rlog = rlog
        self._declare = declare_publisher

    def encode(
        self, target_id: str, seq: int, smoother: Smoother, current: Belief, measurement: Ref = None
    ) -> tuple[bytes, bytes]:
        """Encoded belief (naming the ``(kind, t, seq)`` it follows) and odometry."""
        predicted = smoother.predict(current.t + self.predict_dt_s)
        belief = codecs.BeliefMsg(
            current=current,
            predicted=predicted,
            seq=seq,
            backend=smoother.backend,
            target_id=target_id,
            measurement=measurement,
        )
        return codecs.encode_belief(belief), codecs.encode_odometry_cdr(current, frame_id=self.frame)

    def open(self, target_id: str, track: Track) -> Target:
        """A new target with its publishers (added to the book by the caller)."""
        return Target(
            target_id=target_id,
            track=track,
            last_active=time.monotonic(),
            publisher_belief=self._declare(self.keys.belief(target_id)),
            publisher_odom=self._declare(self.keys.odom(target_id)),
        )

    def count_accepted(self, target: Target) -> None:
        target.seq += 1
        self.counters.incr("accepted")
        self.per_target.incr(target.target_id, "accepted")
        self.tracks.touch(target)

    def publish(self, target: Target, current: Belief, payloads: tuple[bytes, bytes]) -> None:
        self.count_accepted(target)
        if current.t < target.last_published_t:
            self.counters.incr("stale_suppressed")
            return
        target.last_published_t = float(current.t)
        target.publisher_belief.put(payloads[0], encoding=codecs.BELIEF_ENCODING)
        target.publisher_odom.put(payloads[1], encoding=codecs.ODOM_ENCODING)

    def failed(self, target: Target, t_s: float, exc: BaseException) -> None:
        """A commit failed half-way: rebuild the track from its last accepted fixes (or forget it)."""
        self.counters.incr("internal_error")
        self.per_target.reject(target.target_id, "internal_error")
        try:
            target.track.rebuild()
        except Exception as again:
            log.error(
                "estimator: target %s failed (%s) and could not be rebuilt (%s); forgotten",
                target.target_id,
                " ".join(str(exc).split())[:200],
                " ".join(str(again).split())[:200],
            )
            self.drop(target.target_id)
            return
        self.counters.incr("track_rebuilt")
        self.rlog.warning(
            "internal_error",
            "estimator: target %s: update at t=%r failed (%s: %s); nothing published, track rebuilt from "
            "its last %d accepted fixes",
            target.target_id,
            t_s,
            type(exc).__name__,
            " ".join(str(exc).split())[:200],
            len(target.track.recent),
        )

    def drop(self, target_id: str) -> None:
        target = self.tracks.pop(target_id)
        if target is not None:
            target.publisher_belief.undeclare()
            target.publisher_odom.undeclare()

    def close(self) -> None:
        for target in self.tracks.values():
            self.drop(target.target_id)
