"""One position fix through the estimator service: validate, decide, compute, encode, then commit.

(A map-pose sample goes to ``estimator_poses.handle_pose`` instead.) The order is the transaction: every
check that can refuse a fix runs before any smoother is touched (decode, frame, duplicate ``seq``, noise
floor, the ROS stamps of both outputs, time jump, chi-square gate with a dry-run update); then the
smoother update and the encoding of every output; only then are the beliefs published and the track's
bookkeeping advanced. A smoother refusal (``time_order``, ``too_old``, ...) leaves it unchanged by its
own contract. Should the update or the encoding fail anyway, nothing is published, the failure is one
line and ``internal_error``, and the track is rebuilt from its last accepted fixes (``track_rebuilt``):
it keeps tracking instead of being forgotten.

A track restart (``judge``) builds the new smoother aside and swaps it in only once its outputs are
encoded. Beliefs of one track are never published older than one already published for it (a restart
starts a new track and may go back in time once).

A backlog (``handle_batch``: fixes of one target the loop took together) goes through the same pipeline
fix by fix, so each is checked, gated against the belief of the fixes before it, fused and counted
exactly as alone; only the belief of the last accepted one is encoded and published (it names that
fix). A fix superseded inside the batch is committed without outputs: none of its would be published.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bridge.errors import CodecError
from bridge.nodes.counters import Counters
from bridge.nodes.estimator_checks import Fix, check_noise_floor, check_stamps, measurement_cov
from bridge.nodes.estimator_inbox import Position
from bridge.nodes.estimator_poses import handle_pose
from bridge.nodes.estimator_tracks import Policy, TargetCounters, Track, TrackBook, judge
from bridge.nodes.log_limit import RateLimitedLog
from bridge.nodes.seq_tracker import SeqVerdict
from bridge.wire import codecs
from bridge.wire.keys import Keys
from bridge.wire.pose import decode_pose
from estimator import EstimatorError, Smoother, SmootherConfig, make_smoother

log = logging.getLogger("bridge.nodes.estimator")


def estimator_reason(exc: EstimatorError) -> str:
    """Counter slug of an estimator rejection (the class's ``reason`` when it has one)."""
    reason = getattr(type(exc), "reason", None)
    if isinstance(reason, str):
        return reason
    names = {
        "TimeOrderError": "time_order",
        "InvalidMeasurementError": "invalid_measurement",
        "NotInitializedError": "not_initialized",
    }
    for cls in type(exc).__mro__:
        if cls.__name__ in names:
            return names[cls.__name__]
    return "estimator_error"


@dataclass(frozen=True)
class FixRules:
    frame: str = "world"
    predict_dt_s: float = 1.0
    min_sigma_m: float = 1e-4
    policy: Policy = field(default_factory=Policy)


@dataclass(frozen=True)
class _Pending:
    """An accepted fix of a batch whose belief is not published yet (a later one may supersede it)."""

    track: Track
    current: Any
    fix: Fix
    ref: tuple[str, float, int | None]


class FixProcessor:
    """The fix pipeline and the tracks it feeds (used by the service's loop thread only)."""

    def __init__(
        self,
        keys: Keys,
        smoother_config: SmootherConfig,
        rules: FixRules,
        tracks: TrackBook,
        counters: Counters,
        per_target: TargetCounters,
        rlog: RateLimitedLog,
        declare_publisher: Callable[[str], Any],
    ) -> None:
        self.keys = keys
        self.smoother_config = smoother_config
        self.rules = rules
        self.tracks = tracks
        self.counters = counters
        self.per_target = per_target
        self.rlog = rlog
        self._declare = declare_publisher
        self._pending: _Pending | None = None

    # ------------------------------------------------------------------ refusals
    def _reject(self, key: str, target_id: str | None, reason: str, message: str) -> None:
        self.counters.reject(reason)
        if target_id is not None:
            self.per_target.reject(target_id, reason)
        self.rlog.warning(reason, "estimator: rejected position on %.120s (%s): %s", key, reason, message)

    def _decode(self, item: Position) -> tuple[str, Any]:
        """``(target id, PositionMsg)``, or a ``PoseMsg`` for a pose sample."""
        target_id = self.keys.parse_target(item.key)
        if item.payload is None:
            raise CodecError("too_large", f"payload exceeds the limit of {codecs.MAX_JSON_BYTES} bytes")
        if item.kind == "pose":
            return target_id, decode_pose(item.payload, item.encoding)
        return target_id, codecs.decode_position(item.payload, item.encoding)

    def _seq(self, track: Track | None, item: Position, msg: Any) -> SeqVerdict:
        if track is None or msg.seq is None:
            return SeqVerdict.NEW
        before = track.seqs.missed
        verdict = track.seqs.observe(item.source or item.key, msg.seq, anonymous=item.source is None)
        if track.seqs.missed != before:  # a gap opened (+) or a late fix filled one (-)
            self.counters.incr("missed", track.seqs.missed - before)
        return verdict

    # ------------------------------------------------------------------ displaced fixes (overload)
    def bookkeep(self, item: Position) -> None:
        """A fix the inbox displaced to make room: seq bookkeeping and counters only."""
        self.counters.incr("received")
        self.counters.incr("dropped_oldest")
        try:
            target_id, msg = self._decode(item)
        except CodecError as exc:
            self.counters.reject(exc.reason)
            return
        self.per_target.incr(target_id, "received")
        self.per_target.incr(target_id, "dropped_oldest")
        self._seq(self.tracks.get(target_id), item, msg)

    # ------------------------------------------------------------------ the pipeline
    def admit(self, item: Position) -> tuple[str, Any] | None:
        """Decode a fix or pose sample and check its frame; None (rejected, counted) when either fails."""
        try:
            target_id, msg = self._decode(item)
        except CodecError as exc:
            self._reject(item.key, None, exc.reason, str(exc).removeprefix(f"{exc.reason}: "))
            return None
        self.per_target.incr(target_id, "received")
        if msg.frame != self.rules.frame:
            message = f"frame {msg.frame!r}, this estimator works in {self.rules.frame!r}"
            self._reject(item.key, target_id, "wrong_frame", message)
            return None
        return target_id, msg

    def handle(self, item: Position) -> None:
        self.handle_batch([item])

    def handle_batch(self, items: Sequence[Position]) -> None:
        """Samples of one target in arrival order; the belief of the last accepted fix is published."""
        self._pending = None
        last = len(items) - 1
        for i, item in enumerate(items):
            try:
                if item.kind == "pose":
                    self._settle(publish=True)
                    handle_pose(self, item)
                else:
                    self._handle_fix(item, final=i == last)
            except Exception as exc:  # whatever one input does, the others are still processed
                self._internal(exc, "fix")
        try:
            self._settle(publish=True)
        except Exception as exc:
            self._internal(exc, "fix")

    def _internal(self, exc: Exception, kind: str) -> None:
        self.counters.incr("internal_error")
        self.rlog.warning(
            "internal_error",
            "estimator: unexpected %s handling a %s: %s",
            type(exc).__name__,
            kind,
            " ".join(str(exc).split())[:200],
        )
        log.debug("estimator: traceback of the internal error", exc_info=True)

    def _handle_fix(self, item: Position, final: bool) -> None:
        self.counters.incr("received")
        admitted = self.admit(item)
        if admitted is None:
            return
        target_id, msg = admitted
        track = self.tracks.get(target_id)
        verdict = self._seq(track, item, msg)
        if verdict is SeqVerdict.DUPLICATE:
            self._reject(item.key, target_id, "duplicate", f"seq {msg.seq} of this source was seen already")
            return
        if verdict is SeqVerdict.FILLED:
            self.counters.incr("late_filled")
        elif verdict is SeqVerdict.RESTARTED:
            self.counters.incr("source_restart")
        fix = Fix(
            t=msg.t,
            z=np.array([msg.x, msg.y]),
            sigma=msg.sigma,
            cov=msg.cov_matrix(),
            R=measurement_cov(msg.sigma, msg.cov_matrix(), float(self.smoother_config.meas_sigma)),
        )
        try:
            check_noise_floor(fix.R, self.rules.min_sigma_m)
            check_stamps(fix.t, fix.t + self.rules.predict_dt_s)
        except CodecError as exc:
            self._reject(item.key, target_id, exc.reason, str(exc).removeprefix(f"{exc.reason}: "))
            return
        if track is None:
            self._start(item.key, target_id, fix, item, msg)
            return
        v = judge(track, fix, self.rules.policy)
        if v.action == "reject":
            self._reject(item.key, target_id, v.reason, v.message)
        elif v.action == "restart":
            self._settle(publish=False)
            self._restart(item.key, track, v.fixes, v.reason)
        else:
            self._update(item.key, track, fix, msg.seq, final)

    # ------------------------------------------------------------------ commits
    def _outputs(
        self, target_id: str, seq: int, smoother: Smoother, current: Any, measurement: Any = None
    ) -> tuple[bytes, bytes]:
        """Encoded belief (naming the ``(kind, t, seq)`` it follows) and odometry."""
        predicted = smoother.predict(current.t + self.rules.predict_dt_s)
        belief = codecs.BeliefMsg(
            current=current,
            predicted=predicted,
            seq=seq,
            backend=smoother.backend,
            target_id=target_id,
            measurement=measurement,
        )
        return (
            codecs.encode_belief(belief),
            codecs.encode_odometry_cdr(current, frame_id=self.rules.frame),
        )

    def _count_accepted(self, track: Track) -> None:
        track.seq += 1
        self.counters.incr("accepted")
        self.per_target.incr(track.target_id, "accepted")
        self.tracks.touch(track)

    def _publish(self, track: Track, current: Any, payloads: tuple[bytes, bytes]) -> None:
        self._count_accepted(track)
        if current.t < track.last_published_t:
            self.counters.incr("stale_suppressed")
            return
        track.last_published_t = float(current.t)
        track.publisher_belief.put(payloads[0], encoding=codecs.BELIEF_ENCODING)
        track.publisher_odom.put(payloads[1], encoding=codecs.ODOM_ENCODING)

    def _update(self, key: str, track: Track, fix: Fix, seq: int | None = None, final: bool = True) -> None:
        try:
            current = track.smoother.update(fix.t, fix.z, sigma=fix.sigma, cov=fix.cov)
        except EstimatorError as exc:  # refused by the smoother, which is unchanged
            self._reject(key, track.target_id, estimator_reason(exc), str(exc))
            return
        except Exception as exc:
            self._settle(publish=False)  # the rebuild replays the fixes the smoother already holds
            self._failed(track, fix.t, exc)
            return
        self._settle(publish=False)  # superseded by this fix: counted, its belief never published
        self._pending = _Pending(track, current, fix, ("position", fix.t, seq))
        if final:
            self._settle(publish=True)

    def _settle(self, publish: bool) -> None:
        """Commit the pending fix: quietly (a later fix supersedes it), or with its belief published (its
        outputs are encoded first; a failure rebuilds the track without it, as for a lone fix)."""
        p, self._pending = self._pending, None
        if p is None:
            return
        if not publish:
            p.track.recent.append(p.fix)
            self._count_accepted(p.track)
            return
        try:
            payloads = self._outputs(p.track.target_id, p.track.seq + 1, p.track.smoother, p.current, p.ref)
        except Exception as exc:
            self._failed(p.track, p.fix.t, exc)
            return
        p.track.recent.append(p.fix)
        self._publish(p.track, p.current, payloads)

    def _fresh(self, fixes: Iterable[Fix]) -> tuple[Smoother, Any]:
        smoother = make_smoother(self.smoother_config)
        current = None
        for f in sorted(fixes, key=lambda f: f.t):
            current = smoother.update(f.t, f.z, sigma=f.sigma, cov=f.cov)
        return smoother, current

    def _start(self, key: str, target_id: str, fix: Fix, item: Position, msg: codecs.PositionMsg) -> None:
        if len(self.tracks) >= self.tracks.max_targets:
            victim = self.tracks.idle_victim()
            if victim is None:
                message = f"{len(self.tracks)} targets tracked, none idle: {target_id!r} not created"
                self._reject(key, target_id, "too_many_targets", message)
                return
            log.info("estimator: forgetting idle target %s to make room for %s", victim, target_id)
            self._drop(victim)
            self.counters.incr("targets_evicted")
        try:
            smoother, current = self._fresh([fix])
            payloads = self._outputs(target_id, 1, smoother, current)
        except EstimatorError as exc:
            self._reject(key, target_id, estimator_reason(exc), str(exc))
            return
        track = Track(
            target_id=target_id,
            smoother=smoother,
            last_active=time.monotonic(),
            publisher_belief=self._declare(self.keys.belief(target_id)),
            publisher_odom=self._declare(self.keys.odom(target_id)),
        )
        self._seq(track, item, msg)
        track.recent.append(fix)
        self.tracks.add(track)
        self.counters.incr("targets_created")
        self._publish(track, current, payloads)
        log.info("estimator: tracking new target %s (t=%r)", target_id, current.t)

    def _restart(self, key: str, track: Track, fixes: tuple[Fix, ...], why: str) -> None:
        try:
            smoother, current = self._fresh(fixes)
            payloads = self._outputs(track.target_id, track.seq + 1, smoother, current)
        except Exception as exc:
            self._reject(key, track.target_id, "restart_failed", f"restart from {len(fixes)} fixes: {exc}")
            return
        track.smoother = smoother
        track.recent.clear()
        track.recent.extend(fixes)
        track.last_published_t = float("-inf")  # a new track: its first belief may be older
        self.counters.incr("track_restart")
        self.counters.incr(f"track_restart.{why}")
        log.warning(
            "estimator: target %s restarted from %d consistent %s fixes (now t=%r)",
            track.target_id,
            len(fixes),
            why,
            current.t,
        )
        self._publish(track, current, payloads)

    def _failed(self, track: Track, t_s: float, exc: BaseException) -> None:
        self.counters.incr("internal_error")
        self.per_target.reject(track.target_id, "internal_error")
        try:
            smoother, _ = self._fresh(track.recent)
        except Exception as again:
            log.error(
                "estimator: target %s failed (%s) and could not be rebuilt (%s); forgotten",
                track.target_id,
                " ".join(str(exc).split())[:200],
                " ".join(str(again).split())[:200],
            )
            self._drop(track.target_id)
            return
        track.smoother = smoother
        self.counters.incr("track_rebuilt")
        self.rlog.warning(
            "internal_error",
            "estimator: target %s: update at t=%r failed (%s: %s); nothing published, track rebuilt from "
            "its last %d accepted fixes",
            track.target_id,
            t_s,
            type(exc).__name__,
            " ".join(str(exc).split())[:200],
            len(track.recent),
        )

    def _drop(self, target_id: str) -> None:
        track = self.tracks.pop(target_id)
        if track is not None:
            track.publisher_belief.undeclare()
            track.publisher_odom.undeclare()

    def close(self) -> None:
        for track in self.tracks.values():
            self._drop(track.target_id)
