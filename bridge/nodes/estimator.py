"""The estimator service: one fixed-lag smoother per target id, fed over Zenoh.

Wire (docs/wire.md): subscribes ``{prefix}/v1/target/*/position`` with zenoh's advanced subscriber
(history for late joiners, recovery by heartbeat, subscriber detection) and through cache recovery
(``cache_recovery``: each source's cache asked by sequence number whenever the source is found), so a
fix the link lost while this process was frozen or restarting is fetched from the source's cache; with
``state_dir`` its tracks are checkpointed and rebuilt at start (``estimator_checkpoints``); after every
accepted fix (under a backlog: after the last of the fixes coalesced, see below) publishes
``.../belief`` (current + one-step predictive belief, ``predict_dt_s`` ahead) and the ROS 2
``.../odom`` mirror; answers ``.../belief/at?t=<s>``; declares the liveliness token
``{prefix}/v1/alive/estimator/{node_id}``; publishes JSON status counters (totals and per target) on
``{prefix}/v1/status/estimator/{node_id}`` every ``status_period_s``. Map-pose measurements (the
planner's depth registrations) come on ``.../pose`` through the same kind of subscriber and the same
inbox (``estimator_poses``); each accepted one publishes a belief too, which names the measurement it
follows (a late fix or pose is inserted at its own time, so ``current.t`` may be later than it).

Callbacks only hand samples and queries to a bounded inbox (``estimator_inbox``); all work happens in
``run``'s loop, one item at a time, so the smoothers are touched by one thread only. A backlog is
coalesced: with a position fix the loop takes the other fixes of that target still queued (at most
``coalesce_max`` in all), fuses each in order and publishes one belief, the last one's (``coalesced``
counts the fixes that came along). Each fix is a
transaction (``estimator_fixes``): a refused one is a counter plus a rate-limited log line and leaves
every smoother unchanged. Counters: ``received``, ``accepted``, ``rejected.<reason>``, ``missed`` (seq
numbers a source skipped and never delivered), ``missed_transport`` (what zenoh reported no cache could
supply), ``dropped_oldest`` (displaced under overload), ``track_restart``, ``targets_evicted`` (the
README lists every reason).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from bridge.clients.position_source import MAX_CACHE_SAMPLES
from bridge.errors import CodecError
from bridge.nodes.cache_recovery import CacheRecovery
from bridge.nodes.counters import Counters
from bridge.nodes.estimator_checkpoints import TrackCheckpoints
from bridge.nodes.estimator_checks import chi2_threshold
from bridge.nodes.estimator_fixes import FixProcessor, FixRules, estimator_reason
from bridge.nodes.estimator_inbox import Inbox, Position
from bridge.nodes.estimator_queries import answer, parse_time_parameter
from bridge.nodes.estimator_tracks import Policy, TargetCounters, TrackBook
from bridge.nodes.log_limit import RateLimitedLog
from bridge.nodes.session import ZenohSettings, listening, open_session
from bridge.wire import codecs
from bridge.wire.keys import Keys
from estimator import SmootherConfig

__all__ = ["NODE", "EstimatorNode", "estimator_reason", "parse_time_parameter"]

log = logging.getLogger(__name__)

NODE = "estimator"


@dataclass
class EstimatorNode:
    """The service; ``run(stop_event)`` blocks until the event is set (use it in a thread or a process).

    ``ready`` is set once every subscriber, queryable and token is declared; ``counters`` can be read
    from any thread. ``gate_p`` None turns the outlier gate off; ``history`` False subscribes without
    asking sources for their caches (a plain subscriber's behaviour, for comparison benchmarks).
    """

    settings: ZenohSettings
    smoother_config: SmootherConfig = field(default_factory=SmootherConfig)
    node_id: str = "0"
    predict_dt_s: float = 1.0
    status_period_s: float = 1.0
    max_targets: int = 256
    frame: str = "world"
    queue_size: int = 1000  # queued fixes (~1 s at the saturation rate); the oldest is displaced beyond it
    coalesce_max: int = 1  # queued fixes of one target fused per published belief (the command: 64)
    max_queued_queries: int = 256
    max_time_jump_s: float = 60.0
    restart_after: int = 3
    min_sigma_m: float = 1e-4
    gate_p: float | None = 0.9999
    track_timeout_s: float = 30.0
    max_predict_s: float = 3600.0
    history: bool = True
    peer_wait_s: float = 0.0  # wait (bounded) for the peers to settle before subscribing: see ``run``
    log_period_s: float = 10.0
    log_burst: int = 5
    state_dir: str | None = None  # track checkpoints (bridge.nodes.estimator_checkpoints); None: off
    checkpoint_s: float = 5.0

    def __post_init__(self) -> None:
        finite_pos = {
            "predict_dt_s": (self.predict_dt_s, True),
            "status_period_s": (self.status_period_s, False),
            "max_time_jump_s": (self.max_time_jump_s, False),
            "min_sigma_m": (self.min_sigma_m, False),
            "track_timeout_s": (self.track_timeout_s, True),
            "max_predict_s": (self.max_predict_s, False),
            "log_period_s": (self.log_period_s, False),
            "peer_wait_s": (self.peer_wait_s, True),
            "checkpoint_s": (self.checkpoint_s, False),
        }
        for name, (value, zero_ok) in finite_pos.items():
            if not (
                isinstance(value, int | float)
                and math.isfinite(value)
                and (value > 0 or (zero_ok and value == 0))
            ):
                raise ValueError(f"{name} must be finite and {'>=' if zero_ok else '>'} 0, got {value!r}")
        for name in (
            "max_targets",
            "queue_size",
            "coalesce_max",
            "max_queued_queries",
            "restart_after",
            "log_burst",
        ):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)!r}")
        gate = None if self.gate_p is None else chi2_threshold(self.gate_p)  # validates 0 < p < 1
        self.keys = Keys(self.settings.prefix)
        self.keys.alive(NODE, self.node_id)  # validates node_id as a key chunk
        self.counters = Counters(NODE, self.node_id)
        self.per_target = TargetCounters(2 * self.max_targets)
        self.ready = threading.Event()
        self._inbox = Inbox(self.queue_size, self.max_queued_queries)
        self._rlog = RateLimitedLog(log, self.log_period_s, self.log_burst)
        self._tracks = TrackBook(self.max_targets, self.track_timeout_s)
        cfg = self.smoother_config
        policy = Policy(
            max_time_jump_s=float(self.max_time_jump_s),
            gate=gate,
            restart_after=self.restart_after,
            q_c=float(cfg.q_c),
            init_pos_var=float(cfg.init_pos_var),
            init_vel_var=float(cfg.init_vel_var),
        )
        self._rules = FixRules(self.frame, float(self.predict_dt_s), float(self.min_sigma_m), policy)

    # ------------------------------------------------------------------ callbacks: hand over only
    def _on_position(self, sample: Any) -> None:
        # An oversized payload is not copied here: the loop rejects the None stand-in as too large.
        oversized = len(sample.payload) > codecs.MAX_JSON_BYTES
        payload = None if oversized else sample.payload.to_bytes()
        info = sample.source_info
        source = None if info is None else f"{info.source_id.zid}/{info.source_id.eid}"
        self._inbox.put_fix(Position(str(sample.key_expr), payload, str(sample.encoding), source))

    def _on_pose(self, sample: Any) -> None:
        oversized = len(sample.payload) > codecs.MAX_JSON_BYTES
        payload = None if oversized else sample.payload.to_bytes()
        info = sample.source_info
        source = None if info is None else f"{info.source_id.zid}/{info.source_id.eid}"
        self._inbox.put_fix(Position(str(sample.key_expr), payload, str(sample.encoding), source, "pose"))

    def _inbox_has_room(self) -> bool:  # cache recovery waits for room instead of displacing fixes
        return len(self._inbox) < self.queue_size

    def _on_query(self, query: Any) -> None:
        if not self._inbox.put_query(query):
            self.counters.reject("overloaded", prefix="queries_")
            with query:  # finalized here: the querier gets the refusal now, not at its timeout
                query.reply_err(codecs.encode_error("overloaded: too many belief/at queries queued"))

    def _on_miss(self, miss: Any) -> None:
        self.counters.incr("missed_transport", int(miss.nb))
        self._rlog.warning(
            "missed_transport",
            "estimator: %d fix(es) of source %s lost for good (no cache could supply them)",
            int(miss.nb),
            miss.source,
        )

    # ------------------------------------------------------------------ the loop we own
    def run(self, stop_event: threading.Event) -> None:
        """Open a session, declare everything, process inputs until ``stop_event`` is set, close."""
        import zenoh.ext as zext

        with open_session(self.settings) as session:
            self._session = session
            # Optional (cache recovery does not need it): wait (bounded) for the peers, so the
            # subscription's first history query brings the caches of the sources already connected and
            # the recovery queries' replies are mostly duplicates. A source redials within 0.5 s, so the
            # set counts as settled once unchanged for 0.6 s.
            deadline, peers, since = time.monotonic() + self.peer_wait_s, "", time.monotonic()
            while time.monotonic() < deadline and not stop_event.wait(0.02):
                now_peers = ",".join(sorted(str(z) for z in session.info.peers_zid()))
                if now_peers != peers:
                    peers, since = now_peers, time.monotonic()
                elif peers and time.monotonic() - since >= 0.6:
                    break
            # max_samples: without it a history query returns only each source's last sample.
            history = (
                zext.HistoryConfig(detect_late_publishers=True, max_samples=MAX_CACHE_SAMPLES)
                if self.history
                else None
            )
            recovery = zext.RecoveryConfig(periodic_queries=None, heartbeat=True) if self.history else None
            # --- cache recovery (bridge.nodes.cache_recovery): samples pass through it to the inbox
            fix_cache, pose_cache = (
                CacheRecovery(session, key, on, self.counters, has_room=self._inbox_has_room)
                if self.history
                else None
                for key, on in (
                    (self.keys.position("*"), self._on_position),
                    (self.keys.pose("*"), self._on_pose),
                )
            )
            # --- end cache recovery
            sub = zext.declare_advanced_subscriber(
                session,
                self.keys.position("*"),
                self._on_position if fix_cache is None else fix_cache.on_sample,
                history=history,
                recovery=recovery,
                subscriber_detection=True,
            )
            miss_listener = sub.sample_miss_listener(self._on_miss)
            # map poses (the planner's registrations): the same advanced subscriber on the pose key
            pose_sub = zext.declare_advanced_subscriber(
                session,
                self.keys.pose("*"),
                self._on_pose if pose_cache is None else pose_cache.on_sample,
                history=history,
                recovery=recovery,
                subscriber_detection=True,
            )
            pose_miss_listener = pose_sub.sample_miss_listener(self._on_miss)
            for cache in (fix_cache, pose_cache):  # cache recovery: watch the sources' tokens
                if cache is not None:
                    cache.start()
            qbl = session.declare_queryable(self.keys.belief_at("*"), self._on_query)
            token = session.liveliness().declare_token(self.keys.alive(NODE, self.node_id))
            status_pub = session.declare_publisher(self.keys.status(NODE, self.node_id))
            fixes = FixProcessor(
                self.keys,
                self.smoother_config,
                self._rules,
                self._tracks,
                self.counters,
                self.per_target,
                self._rlog,
                session.declare_publisher,
            )
            # --- track checkpoints: restored before the first input is handled
            self._track_ckpt = TrackCheckpoints(self.state_dir, self.checkpoint_s, self.counters)
            self._track_ckpt.restore(fixes)
            log.info(
                "estimator %s ready: backend=%s q_c=%g meas_sigma=%g window=%d, listening on %s",
                self.node_id,
                self.smoother_config.backend,
                self.smoother_config.q_c,
                self.smoother_config.meas_sigma,
                self.smoother_config.window,
                self.keys.position("*"),
            )
            self.ready.set()
            try:
                self._loop(stop_event, fixes, status_pub)
            finally:
                self.ready.clear()
                # Safe order: the miss listener and the subscriber (no more inflow), the queryable and
                # the token, then the publishers; the session closes last (leaving the with block).
                miss_listener.undeclare()
                pose_miss_listener.undeclare()
                sub.undeclare()
                pose_sub.undeclare()
                for cache in (fix_cache, pose_cache):  # cache recovery: held samples go to the inbox
                    if cache is not None:
                        cache.close()
                qbl.undeclare()
                token.undeclare()
                queries, n_fixes = self._inbox.drain()
                for q in queries:
                    with q:
                        q.reply_err(codecs.encode_error("shutting_down: the estimator is stopping"))
                self._track_ckpt.maybe_save(fixes, force=True)  # track checkpoints: the last state
                fixes.close()
                status_pub.undeclare()
                self._rlog.flush()
                log.info(
                    "estimator %s stopped (%d queued fixes left): %s",
                    self.node_id,
                    n_fixes,
                    self.counters.as_dict(),
                )

    def _loop(self, stop_event: threading.Event, fixes: FixProcessor, status_pub: Any) -> None:
        next_status = time.monotonic()
        while not stop_event.is_set():
            now = time.monotonic()
            if now >= next_status:
                undecoded = self._inbox.take_undecoded()
                if undecoded:
                    self.counters.incr("received", undecoded)
                    self.counters.incr("dropped_undecoded", undecoded)
                status_pub.put(self.status_json(), encoding="application/json")
                self._track_ckpt.maybe_save(fixes)  # track checkpoints: every checkpoint_s
                next_status = now + self.status_period_s
            got = self._inbox.get(timeout_s=min(0.05, max(0.0, next_status - now)))
            if got is None:
                continue
            kind, item = got
            # Broad catch: whatever one input does, the service keeps serving the others.
            try:
                if kind == "fix":
                    batch = [item]
                    if item.kind == "position" and self.coalesce_max > 1:
                        batch += self._inbox.take_more(item.key, self.coalesce_max - 1)
                        if len(batch) > 1:
                            self.counters.incr("coalesced", len(batch) - 1)
                    fixes.handle_batch(batch)
                elif kind == "displaced":
                    fixes.bookkeep(item)
                else:
                    self._handle_query(item)
            except Exception as exc:
                self.counters.incr("internal_error")
                self._rlog.warning(
                    "internal_error",
                    "estimator: unexpected %s handling a %s: %s",
                    type(exc).__name__,
                    kind,
                    " ".join(str(exc).split())[:200],
                )
                log.debug("estimator: traceback of the internal error", exc_info=True)

    def status_json(self) -> bytes:
        """The status payload: counters, the targets tracked, and counts per recently active target."""
        session = getattr(self, "_session", None)
        return self.counters.to_json(
            backend=self.smoother_config.backend,
            targets=sorted(self._tracks.ids),
            wire_version=codecs.WIRE_VERSION,
            per_target=self.per_target.snapshot(),
            queued=len(self._inbox),
            listen=listening(session) if session is not None else [],
        )

    # ------------------------------------------------------------------ belief/at queries
    def _handle_query(self, query: Any) -> None:
        self.counters.incr("queries")
        with query:  # finalize now, or the querier waits for its timeout
            try:
                belief = answer(
                    self.keys, self._tracks, str(query.key_expr), query.parameters, self.max_predict_s
                )
                payload = codecs.encode_belief_single(belief)
            except CodecError as exc:
                self.counters.reject(exc.reason, prefix="queries_")
                self._rlog.warning(
                    f"queries_{exc.reason}",
                    "estimator: belief/at query %.160s rejected: %s",
                    query.selector,
                    exc,
                )
                query.reply_err(codecs.encode_error(str(exc)), encoding="application/json")
                return
            query.reply(str(query.key_expr), payload, encoding=codecs.BELIEF_ENCODING)
            self.counters.incr("queries_ok")
