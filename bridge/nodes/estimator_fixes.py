"""Position fixes through the estimator service: admit, check (the core track), update, then publish.

The order is the transaction. Every check that can refuse a fix runs before any smoother is touched:
decode and frame (``Admission``), the ROS stamps of both outputs (wire glue), then the core checks of
``estimator.track.Track.check`` (duplicate ``seq``, noise floor, time jump, chi-square gate with a
dry-run update, the restart rule). Then the smoother update and the encoding of every output; only
then are the beliefs published and the target's bookkeeping advanced. A smoother refusal
(``time_order``, ``too_old``, ...) leaves it unchanged by its own contract; should the update or the
encoding fail anyway, ``Outputs.failed`` rebuilds the track from its last accepted fixes.

A track restart builds the new smoother aside and swaps it in only once its outputs are encoded (a
restart starts a new track, whose first belief may be older than the last one published).

A backlog (``handle_batch``: fixes of one target the loop took together) goes through the same pipeline
fix by fix, so each is checked, gated against the belief of the fixes before it, fused and counted
exactly as alone; only the belief of the last accepted one is encoded and published (it names that
fix). A fix superseded inside the batch is committed without outputs: none of its would be published.
With ``batch_max`` > 1 the accepted fixes of a batch are held (``Track.defer``: the next fix is gated
against the belief a Kalman step carries past them, ``estimator.gate``) and fused in one smoother
update (``Track.flush``) at the end of the batch, every ``batch_max`` fixes, or before a fix that
cannot be held (a late fix, a restart); the result equals one update per fix to rounding. A fix alone
in its batch takes the one-update path, bit for bit as before.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

from bridge.errors import CodecError
from bridge.nodes.estimator_admit import Admission, Refusals
from bridge.nodes.estimator_inbox import Position
from bridge.nodes.estimator_outputs import Outputs, Ref, check_stamps
from bridge.nodes.estimator_tracks import Target
from estimator import Belief, EstimatorError, SmootherConfig
from estimator.sequence import SeqVerdict
from estimator.track import Action, Stamped, Track, TrackPolicy, Verdict, reason_of

log = logging.getLogger("bridge.nodes.estimator")


@dataclass(frozen=True)
class _Pending:
    """An accepted fix of a batch whose belief is not published yet (a later one may supersede it)."""

    target: Target
    current: Belief
    fix: Stamped
    ref: Ref


@dataclass(frozen=True)
class _Held:
    """An accepted fix of a batch held for the batch's smoother update (``Track.defer``)."""

    key: str
    target: Target
    fix: Stamped
    seq: int | None


class FixStage:
    """Checks, update and commit of position fixes (used by the service's loop thread only)."""

    def __init__(
        self,
        smoother_config: SmootherConfig,
        policy: TrackPolicy,
        admission: Admission,
        outputs: Outputs,
        refusals: Refusals,
        batch_max: int = 1,
    ) -> None:
        self.batch_max = batch_max  # accepted fixes of a batch fused per smoother update (1: one each)
        self.smoother_config = smoother_config
        self.policy = policy
        self.admission = admission
        self.outputs = outputs
        self.refusals = refusals
        self.counters = refusals.counters
        self.tracks = admission.tracks
        self._pending: _Pending | None = None
        self._held: list[_Held] = []

    def handle_batch(self, items: Sequence[Position]) -> None:
        """Fixes of one target in arrival order; the belief of the last accepted one is published."""
        self._pending = None
        self._held = []
        last = len(items) - 1
        for i, item in enumerate(items):
            try:
                self._handle(item, final=i == last)
            except Exception as exc:  # whatever one input does, the others are still processed
                self.refusals.internal(exc, "fix")
        try:
            self._settle(publish=True)
        except Exception as exc:
            self.refusals.internal(exc, "fix")

    def _handle(self, item: Position, final: bool) -> None:
        self.counters.incr("received")
        admitted = self.admission.admit(item)
        if admitted is None:
            return
        target_id, msg = admitted
        target = self.tracks.get(target_id)
        track = target.track if target is not None else Track(self.smoother_config, self.policy)
        sv = self.admission.seq(track, item, msg)  # recorded first: a refused fix is still one received
        if sv is SeqVerdict.DUPLICATE:
            self.refusals.reject(
                item.key, target_id, "duplicate", f"seq {msg.seq} of this source was seen already"
            )
            return
        self._count_seq(sv)
        try:
            fix = track.stamped(msg.t, (msg.x, msg.y), msg.sigma, msg.cov_matrix())
            check_stamps(fix.t_s, fix.t_s + self.outputs.predict_dt_s)  # the ROS stamps of the outputs
        except CodecError as exc:
            self.refusals.codec(item.key, target_id, exc)
            return
        except EstimatorError as exc:
            self.refusals.reject(item.key, target_id, reason_of(exc), str(exc))
            return
        v = track.check(fix)  # its seq is recorded already
        if v.action is Action.REJECT:
            self.refusals.reject(item.key, target_id, v.reason, v.message)
        elif target is None:
            self._start(item.key, target_id, track, fix)
        elif v.action is Action.RESTART:
            self._settle(publish=False)
            self._restart(item.key, target, v)
        else:
            self._update(item.key, target, fix, msg.seq, final)

    def _count_seq(self, sv: SeqVerdict) -> None:
        if sv is SeqVerdict.FILLED:
            self.counters.incr("late_filled")
        elif sv is SeqVerdict.RESTARTED:
            self.counters.incr("source_restart")

    # ------------------------------------------------------------------ commits
    def _update(self, key: str, target: Target, fix: Stamped, seq: int | None, final: bool) -> None:
        alone = final and not self._held  # nothing to fuse it with: the gate need not carry past it
        if self.batch_max > 1 and not alone and target.track.defer(fix):  # fused with the next fixes
            self._held.append(_Held(key, target, fix, seq))
            if final or len(self._held) >= self.batch_max:
                self._settle(publish=final)
            return
        self._flush()  # the held fixes go first
        try:
            current = target.track.update(fix)
        except EstimatorError as exc:  # refused by the smoother, which is unchanged
            self.refusals.reject(key, target.target_id, reason_of(exc), str(exc))
            return
        except Exception as exc:
            self._settle(publish=False)  # the rebuild replays the fixes the smoother already holds
            self.outputs.failed(target, fix.t_s, exc)
            return
        self._settle(publish=False)  # superseded by this fix: counted, its belief never published
        self._pending = _Pending(target, current, fix, ("position", fix.t_s, seq))
        if final:
            self._settle(publish=True)

    def _flush(self) -> None:
        """Fuse the held fixes in one smoother update: the last becomes the pending fix, the others are
        committed quietly (a failure commits them too and rebuilds the track from them, without the last,
        as a lone fix's failure would)."""
        held, self._held = self._held, []
        if not held:
            return
        target, last = held[0].target, held[-1]
        try:
            current = target.track.flush()
        except EstimatorError as exc:  # refused by the smoother, which is unchanged
            for h in held:
                self.refusals.reject(h.key, target.target_id, reason_of(exc), str(exc))
            return
        except Exception as exc:
            self._quiet()
            self._commit_quietly(held[:-1])
            self.outputs.failed(target, last.fix.t_s, exc)
            return
        assert current is not None
        self._quiet()  # a fix updated before these: superseded
        self._commit_quietly(held[:-1])
        self._pending = _Pending(target, current, last.fix, ("position", last.fix.t_s, last.seq))

    def _commit_quietly(self, held: Sequence[_Held]) -> None:
        for h in held:
            h.target.track.commit(h.fix)
            self.outputs.count_accepted(h.target)

    def _quiet(self) -> None:
        p, self._pending = self._pending, None
        if p is not None:
            p.target.track.commit(p.fix)
            self.outputs.count_accepted(p.target)

    def _settle(self, publish: bool) -> None:
        """Fuse the held fixes, then commit the pending fix: quietly (a later fix supersedes it), or with
        its belief published (its outputs are encoded first; a failure rebuilds the track without it, as
        for a lone fix)."""
        self._flush()
        if not publish:
            self._quiet()
            return
        p, self._pending = self._pending, None
        if p is None:
            return
        t = p.target
        try:
            payloads = self.outputs.encode(t.target_id, t.seq + 1, t.smoother, p.current, p.ref)
        except Exception as exc:
            self.outputs.failed(t, p.fix.t_s, exc)
            return
        t.track.commit(p.fix)
        self.outputs.publish(t, p.current, payloads)

    def _start(self, key: str, target_id: str, track: Track, fix: Stamped) -> None:
        if len(self.tracks) >= self.tracks.max_targets:
            victim = self.tracks.idle_victim()
            if victim is None:
                message = f"{len(self.tracks)} targets tracked, none idle: {target_id!r} not created"
                self.refusals.reject(key, target_id, "too_many_targets", message)
                return
            log.info("estimator: forgetting idle target %s to make room for %s", victim, target_id)
            self.outputs.drop(victim)
            self.counters.incr("targets_evicted")
        try:
            current = track.update(fix)
            assert track.smoother is not None
            payloads = self.outputs.encode(target_id, 1, track.smoother, current)
        except EstimatorError as exc:
            self.refusals.reject(key, target_id, reason_of(exc), str(exc))
            return
        target = self.outputs.open(target_id, track)
        track.commit(fix)
        self.tracks.add(target)
        self.counters.incr("targets_created")
        self.outputs.publish(target, current, payloads)
        log.info("estimator: tracking new target %s (t=%r)", target_id, current.t)

    def _restart(self, key: str, target: Target, v: Verdict) -> None:
        try:
            smoother, current = target.track.fresh(v.fixes)
            payloads = self.outputs.encode(target.target_id, target.seq + 1, smoother, current)
        except Exception as exc:
            message = f"restart from {len(v.fixes)} fixes: {exc}"
            self.refusals.reject(key, target.target_id, "restart_failed", message)
            return
        target.track.restart(smoother, v.fixes)
        target.last_published_t = float("-inf")  # a new track: its first belief may be older
        self.counters.incr("track_restart")
        self.counters.incr(f"track_restart.{v.reason}")
        log.warning(
            "estimator: target %s restarted from %d consistent %s fixes (now t=%r)",
            target.target_id,
            len(v.fixes),
            v.reason,
            current.t,
        )
        self.outputs.publish(target, current, payloads)
