"""The estimator service: one fixed-lag smoother per target id, fed over Zenoh.

Wire (docs/wire.md): subscribes ``{prefix}/v1/target/*/position`` with zenoh's advanced subscriber
(history for late joiners, recovery by heartbeat, subscriber detection), so a fix the link lost while
this process was frozen or restarting is fetched from the source's cache; after every accepted fix
(under a backlog: after the last of the fixes coalesced, see below) publishes ``.../belief`` (current
+ one-step predictive belief, ``predict_dt_s`` ahead) and the ROS 2 ``.../odom`` mirror; answers
``.../belief/at?t=<s>``; declares the liveliness token
``{prefix}/v1/alive/estimator/{node_id}``; publishes JSON status counters (totals and per target) on
``{prefix}/v1/status/estimator/{node_id}`` every ``status_period_s``. Map-pose measurements (the
planner's depth registrations) come on ``.../pose`` through the same kind of subscriber and the same
inbox (``estimator_poses``); each accepted one publishes a belief too, which names the measurement it
follows (a late fix or pose is inserted at its own time, so ``current.t`` may be later than it).

The node wires stages passed in as objects: ingest (``estimator_ingest``: callbacks only hand samples
and queries to a bounded inbox, ``estimator_inbox``) -> admission (``estimator_admit``: decode, frame,
refusal counters) -> checks and update (``estimator_fixes``, over the core ``estimator.track.Track``;
poses: ``estimator_poses``) -> publish (``estimator_outputs``); queries (``estimator_queries``). All
work happens in ``run``'s loop, one item at a time, so the smoothers are touched by one thread only.
Its settings are ``EstimatorNodeConfig`` (``estimator_settings``, the ``[estimator_node]`` table).

A backlog is coalesced: with a position fix the loop takes the other fixes of that target still queued
(at most ``coalesce_max`` in all), fuses each in order and publishes one belief, the last one's
(``coalesced`` counts the fixes that came along). Each fix is a transaction: a refused one is a counter
plus a rate-limited log line and leaves every smoother unchanged. Counters: ``received``,
``accepted``, ``rejected.<reason>``, ``missed`` (seq numbers a source skipped and never delivered),
``missed_transport`` (what zenoh reported no cache could supply), ``dropped_oldest`` (displaced under
overload), ``track_restart``, ``targets_evicted`` (the README lists every reason).
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from bridge.errors import CodecError
from bridge.net.history import MAX_CACHE_SAMPLES
from bridge.net.session import ZenohSettings, listening, open_session
from bridge.nodes.cache_recovery import CacheRecovery
from bridge.nodes.counters import Counters
from bridge.nodes.estimator_admit import Admission, Refusals
from bridge.nodes.estimator_checkpoints import TrackCheckpoints
from bridge.nodes.estimator_fixes import FixStage
from bridge.nodes.estimator_inbox import Inbox, Position
from bridge.nodes.estimator_ingest import Ingest
from bridge.nodes.estimator_outputs import Outputs
from bridge.nodes.estimator_poses import PoseStage
from bridge.nodes.estimator_queries import QueryStage
from bridge.nodes.estimator_settings import EstimatorNodeConfig
from bridge.nodes.estimator_share import Shares
from bridge.nodes.estimator_tracks import TargetCounters, TrackBook
from bridge.nodes.log_limit import RateLimitedLog
from bridge.wire import codecs
from bridge.wire.keys import Keys
from estimator import SmootherConfig, make_smoother

__all__ = ["NODE", "EstimatorNode", "EstimatorNodeConfig"]

log = logging.getLogger(__name__)

NODE = "estimator"


def wait_for_peers(session: Any, wait_s: float, stop_event: threading.Event) -> None:
    """Wait (bounded by ``wait_s``) until the set of peers is non-empty and settled.

    Optional: cache recovery (``cache_recovery``) fetches a source's cache by sequence number whenever
    the source is found, so no fix depends on this wait. It only makes the start quieter: the
    subscription's first history query then brings the caches of the sources already connected, and
    the recovery queries' replies are mostly duplicates. A source redials within 0.5 s, so the set
    counts as settled once unchanged for 0.6 s."""
    deadline, peers, since = time.monotonic() + wait_s, "", time.monotonic()
    while time.monotonic() < deadline and not stop_event.wait(0.02):
        now_peers = ",".join(sorted(str(z) for z in session.info.peers_zid()))
        if now_peers != peers:
            peers, since = now_peers, time.monotonic()
        elif peers and time.monotonic() - since >= 0.6:
            return


@dataclass
class _Declared:
    """What ``run`` declared, undeclared in this order: no more inflow first, the publishers last."""

    inflow: list[Any]  # miss listeners, subscribers, the queryable, the token
    status_pub: Any
    caches: list[CacheRecovery]  # closed once the subscribers are gone: held samples go to the inbox
    share: list[Any]  # the share group's watch and token (undeclared last)


class EstimatorNode:
    """The service; ``run(stop_event)`` blocks until the event is set (use it in a thread or a process).

    ``ready`` is set once every subscriber, queryable and token is declared; ``counters`` can be read
    from any thread. ``config`` (``EstimatorNodeConfig``) holds every setting apart from the smoother's.
    """

    def __init__(
        self,
        settings: ZenohSettings,
        smoother_config: SmootherConfig | None = None,
        node_id: str = "0",
        config: EstimatorNodeConfig | None = None,
    ) -> None:
        self.settings = settings
        self.smoother_config = SmootherConfig() if smoother_config is None else smoother_config
        self.node_id = node_id
        self.config = cfg = EstimatorNodeConfig() if config is None else config
        self.policy = cfg.policy()
        self.keys = Keys(settings.prefix)
        self.keys.alive(NODE, node_id)  # validates node_id as a key chunk
        self.counters = Counters(NODE, node_id)
        self.per_target = TargetCounters(2 * cfg.max_targets)
        self.ready = threading.Event()
        self._session: Any = None
        self._inbox = Inbox(cfg.queue_size, cfg.max_queued_queries)
        self._rlog = RateLimitedLog(log, cfg.log_period_s, cfg.log_burst)
        self._tracks = TrackBook(cfg.max_targets, cfg.track_timeout_s)
        self.refusals = Refusals(self.counters, self.per_target, self._rlog)
        self.admission = Admission(self.keys, cfg.frame, self._tracks, self.refusals)
        self.queries = QueryStage(self.keys, self._tracks, self.counters, self._rlog, cfg.max_predict_s)
        self.ingest = Ingest(self._inbox, self.counters, self._rlog, self.queries)
        group = cfg.share_group
        self.shares = None if group is None else Shares(self.keys, group, node_id, self.counters)
        self._caches: list[CacheRecovery] = []

    def _stages(self, declare_publisher: Any) -> tuple[FixStage, PoseStage, Outputs]:
        cfg = self.config
        outputs = Outputs(
            self.keys,
            cfg.frame,
            float(cfg.predict_dt_s),
            self._tracks,
            self.counters,
            self.per_target,
            self._rlog,
            declare_publisher,
        )
        fixes = FixStage(
            self.smoother_config, self.policy, self.admission, outputs, self.refusals, cfg.batch_max
        )
        return fixes, PoseStage(self.admission, outputs, self.refusals), outputs

    # ------------------------------------------------------------------ the loop we own
    def run(self, stop_event: threading.Event) -> None:
        """Open a session, declare everything, process inputs until ``stop_event`` is set, close."""
        with open_session(self.settings) as session:
            self._session = session
            # The backend's import (gtsam: seconds on a loaded machine) happens here, before the token,
            # and not at the first fix, where it would hold the loop and its status publications.
            make_smoother(self.smoother_config)
            wait_for_peers(session, self.config.peer_wait_s, stop_event)
            declared = self._declare(session)
            self._caches = declared.caches
            fixes, poses, outputs = self._stages(session.declare_publisher)
            # restored before the loop handles the first input (inputs wait in the inbox meanwhile)
            cfg = self.config
            self._checkpoints = TrackCheckpoints(cfg.state_dir, cfg.checkpoint_s, self.counters)
            self._checkpoints.restore(fixes)
            sc = self.smoother_config
            log.info(
                "estimator %s ready: backend=%s q_c=%g meas_sigma=%g window=%d, listening on %s",
                self.node_id,
                sc.backend,
                sc.q_c,
                sc.meas_sigma,
                sc.window,
                self.keys.position("*"),
            )
            self.ready.set()
            try:
                self._loop(stop_event, fixes, poses, declared.status_pub)
            finally:
                self.ready.clear()
                self._shutdown(declared, outputs, fixes)

    def _declare(self, session: Any) -> _Declared:
        import zenoh.ext as zext

        history = recovery = None
        if self.config.history:  # max_samples: without it a history query gives each source's last only
            history = zext.HistoryConfig(detect_late_publishers=True, max_samples=MAX_CACHE_SAMPLES)
            recovery = zext.RecoveryConfig(periodic_queries=None, heartbeat=True)
        share = [] if self.shares is None else self.shares.declare(session)  # members known first
        subs, listeners, caches = [], [], []
        # position fixes, and map poses (the planner's registrations) through the same kind of subscriber;
        # with history, through cache recovery: each source's cache asked by sequence number once found
        inputs: tuple[tuple[str, Callable[[Any], None]], ...] = (
            (self.keys.position("*"), self.ingest.on_position),
            (self.keys.pose("*"), self.ingest.on_pose),
        )
        for key, callback in inputs:
            if self.shares is not None:  # only the samples of this member's targets go on
                callback = self.shares.gate(callback)
            if self.config.history:
                cache = CacheRecovery(session, key, callback, self.counters, has_room=self._inbox_has_room)
                caches.append(cache)
                callback = cache.on_sample
            sub = zext.declare_advanced_subscriber(
                session, key, callback, history=history, recovery=recovery, subscriber_detection=True
            )
            subs.append(sub)
            listeners.append(sub.sample_miss_listener(self.ingest.on_miss))
        for cache in caches:  # watch the sources' liveliness tokens
            cache.start()
        on_query: Callable[[Any], None] = self.ingest.on_query
        if self.shares is not None:  # a query on a target owned elsewhere is that member's to answer
            on_query = self.shares.gate_query(on_query)
        qbl = session.declare_queryable(self.keys.belief_at("*"), on_query)
        token = session.liveliness().declare_token(self.keys.alive(NODE, self.node_id))
        status_pub = session.declare_publisher(self.keys.status(NODE, self.node_id))
        return _Declared([*listeners, *subs, qbl, token], status_pub, caches, share)

    def _inbox_has_room(self) -> bool:  # cache recovery waits for room instead of displacing fixes
        return len(self._inbox) < self.config.queue_size

    def _shutdown(self, declared: _Declared, outputs: Outputs, fixes: FixStage) -> None:
        for handle in declared.inflow[:-2]:  # miss listeners and subscribers
            handle.undeclare()
        for cache in declared.caches:
            cache.close()
        for handle in declared.inflow[-2:]:  # the queryable and the token
            handle.undeclare()
        queries, n_fixes = self._inbox.drain()
        for q in queries:
            self.queries.refuse(q, "shutting_down: the estimator is stopping")
        self._checkpoints.maybe_save(fixes, force=True)  # the last state
        outputs.close()
        declared.status_pub.undeclare()
        for handle in declared.share:
            handle.undeclare()
        self._rlog.flush()
        log.info(
            "estimator %s stopped (%d queued fixes left): %s", self.node_id, n_fixes, self.counters.as_dict()
        )

    def _loop(self, stop_event: threading.Event, fixes: FixStage, poses: PoseStage, status_pub: Any) -> None:
        next_status = time.monotonic()
        shares_seen = -1  # the first pass drops restored tracks owned elsewhere
        while not stop_event.is_set():
            if self.shares is not None and self.shares.version != shares_seen:
                shares_seen = self.shares.version
                self._rebalance(fixes.outputs)
            now = time.monotonic()
            if now >= next_status:
                self._publish_status(status_pub)
                self._checkpoints.maybe_save(fixes)  # every checkpoint_s (with a state_dir)
                next_status = now + self.config.status_period_s
            got = self._inbox.get(timeout_s=min(0.05, max(0.0, next_status - now)))
            if got is None:
                continue
            kind, item = got
            if kind == "fix" and not self._still_owned(item):
                continue
            try:  # broad: whatever one input does, the service keeps serving the others
                if kind == "fix" and item.kind == "pose":
                    poses.handle(item)
                elif kind == "fix":
                    fixes.handle_batch(self._batch(item))
                elif kind == "displaced":
                    self.admission.bookkeep(item)
                else:
                    self.queries.handle(item)
            except Exception as exc:
                self.refusals.internal(exc, kind)

    def _still_owned(self, item: Position) -> bool:
        """False for a fix queued before its target went to another member (counted ``not_owned``)."""
        if self.shares is None:
            return True
        try:
            target_id = self.keys.parse_target(item.key)
        except CodecError:
            return True  # refused by admission, which counts it
        if self.shares.owns(target_id):
            return True
        self.counters.incr("not_owned")
        return False

    def _rebalance(self, outputs: Outputs) -> None:
        """The share group changed: forget the targets owned elsewhere now, replay the sources' caches
        of the targets this member took over (their fixes so far went to another member)."""
        assert self.shares is not None
        for target_id in sorted(self._tracks.ids):
            if not self.shares.owns(target_id):
                outputs.drop(target_id)
                self.counters.incr("targets_handed_off")
                log.info("estimator %s: target %s handed to another member", self.node_id, target_id)
        shares = self.shares
        for target_id in shares.gained():
            if target_id in self._tracks.ids:
                shares.take(target_id)
                continue
            if not self._caches:  # no history: nothing to replay, the next live fix starts the track
                shares.take(target_id)
            keys = (self.keys.position(target_id), self.keys.pose(target_id))
            # the gate opens inside the position cache's lock, with its replay: no live fix of the target
            # reaches the track before the older fixes the replay hands over (poses follow in their turn)
            asked = 0
            for i, (cache, key) in enumerate(zip(self._caches, keys, strict=False)):
                opened = functools.partial(shares.take, target_id) if i == 0 else None
                asked += cache.replay(key, first=opened)
            self.counters.incr("targets_taken_over")
            log.info(
                "estimator %s: took over target %s (%d source caches replayed)",
                self.node_id,
                target_id,
                asked,
            )

    def _batch(self, first: Position) -> list[Position]:
        """``first`` and the fixes of its target still queued (at most ``coalesce_max`` in all)."""
        batch = [first]
        if self.config.coalesce_max > 1:
            batch += self._inbox.take_more(first.key, self.config.coalesce_max - 1)
            if len(batch) > 1:
                self.counters.incr("coalesced", len(batch) - 1)
        return batch

    def _publish_status(self, status_pub: Any) -> None:
        undecoded = self._inbox.take_undecoded()
        if undecoded:
            self.counters.incr("received", undecoded)
            self.counters.incr("dropped_undecoded", undecoded)
        status_pub.put(self.status_json(), encoding="application/json")

    def status_json(self) -> bytes:
        """The status payload: counters, the targets tracked, and counts per recently active target."""
        session = self._session
        return self.counters.to_json(
            backend=self.smoother_config.backend,
            targets=sorted(self._tracks.ids),
            wire_version=codecs.WIRE_VERSION,
            per_target=self.per_target.snapshot(),
            queued=len(self._inbox),
            listen=listening(session) if session is not None else [],
            share=None if (sh := self.shares) is None else {"group": sh.group, "members": sorted(sh.members)},
        )
