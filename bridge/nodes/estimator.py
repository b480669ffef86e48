"""The estimator service: one fixed-lag smoother per target id, fed over Zenoh.

Wire (docs/wire.md): subscribes ``{prefix}/v1/target/*/position``; after every accepted measurement
publishes ``.../belief`` (current + one-step predictive belief, ``predict_dt_s`` ahead) and the ROS 2
``.../odom`` mirror; answers ``.../belief/at?t=<s>`` (the belief at that time; without ``t`` the latest
one); declares the liveliness token ``{prefix}/v1/alive/estimator/{node_id}``; publishes JSON status
counters on ``{prefix}/v1/status/estimator/{node_id}`` every ``status_period_s``.

Callbacks only hand samples and queries to a queue; all work happens in ``run``'s loop, one item at a
time, so the smoothers are touched by one thread only. A rejected input (bad payload, bad key, wrong
frame, time going backwards) is one log line with its reason plus a counter, never a crash, and it leaves
every smoother unchanged. A new target id gets a fresh smoother on its first *valid* measurement (the
simulator uses a fresh id per episode); beyond ``max_targets`` the least recently updated is forgotten.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bridge.errors import CodecError
from bridge.nodes.counters import Counters
from bridge.nodes.session import ZenohSettings, listening, open_session
from bridge.wire import codecs
from bridge.wire.keys import Keys
from estimator import (
    EstimatorError,
    InvalidMeasurementError,
    NotInitializedError,
    Smoother,
    SmootherConfig,
    TimeOrderError,
    make_smoother,
)
from estimator.belief import Belief

log = logging.getLogger(__name__)

NODE = "estimator"
_ESTIMATOR_REASONS: tuple[tuple[type[EstimatorError], str], ...] = (
    (TimeOrderError, "time_order"),
    (InvalidMeasurementError, "invalid_measurement"),
    (NotInitializedError, "not_initialized"),
)


def estimator_reason(exc: EstimatorError) -> str:
    """Counter slug of an estimator rejection."""
    for cls, reason in _ESTIMATOR_REASONS:
        if isinstance(exc, cls):
            return reason
    return "estimator_error"


@dataclass
class _Target:
    smoother: Smoother
    publisher_belief: Any
    publisher_odom: Any
    seq: int = 0


@dataclass(frozen=True)
class _Position:
    key: str
    payload: bytes | None  # None: larger than the limit, not copied
    encoding: str


@dataclass
class EstimatorNode:
    """The service; ``run(stop_event)`` blocks until the event is set (use it in a thread or a process).

    ``ready`` is set once every subscriber, queryable and token is declared; ``counters`` can be read
    from any thread.
    """

    settings: ZenohSettings
    smoother_config: SmootherConfig = field(default_factory=SmootherConfig)
    node_id: str = "0"
    predict_dt_s: float = 1.0
    status_period_s: float = 1.0
    max_targets: int = 256
    frame: str = "world"
    queue_size: int = 10_000

    def __post_init__(self) -> None:
        if not (math.isfinite(self.predict_dt_s) and self.predict_dt_s >= 0.0):
            raise ValueError(f"predict_dt_s must be finite and >= 0, got {self.predict_dt_s!r}")
        if not (self.status_period_s > 0.0 and self.max_targets >= 1):
            raise ValueError("status_period_s must be > 0 and max_targets >= 1")
        self.keys = Keys(self.settings.prefix)
        self.keys.alive(NODE, self.node_id)  # validates node_id as a key chunk
        self.counters = Counters(NODE, self.node_id)
        self.ready = threading.Event()
        self._inbox: queue.Queue[_Position | Any] = queue.Queue(maxsize=self.queue_size)
        self._targets: OrderedDict[str, _Target] = OrderedDict()
        self._target_ids: tuple[str, ...] = ()  # immutable snapshot for readers on other threads

    # ------------------------------------------------------------------ callbacks: hand over only
    def _on_position(self, sample: Any) -> None:
        # An oversized payload is not copied here: the loop rejects the None stand-in as too large.
        oversized = len(sample.payload) > codecs.MAX_JSON_BYTES
        payload = None if oversized else sample.payload.to_bytes()
        self._enqueue(_Position(str(sample.key_expr), payload, str(sample.encoding)))

    def _on_query(self, query: Any) -> None:
        self._enqueue(query)

    def _enqueue(self, item: Any) -> None:
        try:
            self._inbox.put_nowait(item)
        except queue.Full:
            self.counters.incr("dropped_overflow")
            if isinstance(item, _Position):
                return
            item.drop()

    # ------------------------------------------------------------------ the loop we own
    def run(self, stop_event: threading.Event) -> None:
        """Open a session, declare everything, process inputs until ``stop_event`` is set, close."""
        with open_session(self.settings) as session:
            self._session = session
            sub = session.declare_subscriber(self.keys.position("*"), self._on_position)
            qbl = session.declare_queryable(self.keys.belief_at("*"), self._on_query)
            token = session.liveliness().declare_token(self.keys.alive(NODE, self.node_id))
            status_pub = session.declare_publisher(self.keys.status(NODE, self.node_id))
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
            next_status = time.monotonic()
            try:
                while not stop_event.is_set():
                    now = time.monotonic()
                    if now >= next_status:
                        status_pub.put(self.status_json(), encoding="application/json")
                        next_status = now + self.status_period_s
                    try:
                        item = self._inbox.get(timeout=min(0.05, max(0.0, next_status - now)))
                    except queue.Empty:
                        continue
                    self._handle(item)
            finally:
                self.ready.clear()
                # Stop the inflow first, then finalize what is still queued (queriers get no reply).
                token.undeclare()
                sub.undeclare()
                qbl.undeclare()
                for q in self._drain():
                    if not isinstance(q, _Position):
                        q.drop()
                for t in self._targets.values():
                    t.publisher_belief.undeclare()
                    t.publisher_odom.undeclare()
                self._targets.clear()
                self._target_ids = ()
                status_pub.undeclare()
                log.info("estimator %s stopped: %s", self.node_id, self.counters.as_dict())

    def _drain(self) -> list[Any]:
        items = []
        while True:
            try:
                items.append(self._inbox.get_nowait())
            except queue.Empty:
                return items

    def _handle(self, item: Any) -> None:
        # Broad catch: whatever one input does, the service keeps serving the others.
        try:
            if isinstance(item, _Position):
                self._handle_position(item)
            else:
                self._handle_query(item)
        except Exception:
            self.counters.incr("internal_error")
            log.exception("estimator: unexpected error handling an input")

    def status_json(self) -> bytes:
        """The status payload: counters plus the targets currently tracked."""
        return self.counters.to_json(
            backend=self.smoother_config.backend,
            targets=sorted(self._target_ids),
            wire_version=codecs.WIRE_VERSION,
            listen=listening(session) if (session := getattr(self, "_session", None)) is not None else [],
        )

    # ------------------------------------------------------------------ measurements
    def _reject(self, key: str, reason: str, message: str) -> None:
        self.counters.reject(reason)
        log.warning("estimator: rejected position on %s (%s): %s", key, reason, message)

    def _handle_position(self, item: _Position) -> None:
        self.counters.incr("received")
        try:
            target_id = self.keys.parse_target(item.key)
            if item.payload is None:
                raise CodecError("too_large", f"payload exceeds the limit of {codecs.MAX_JSON_BYTES} bytes")
            msg = codecs.decode_position(item.payload, item.encoding)
        except CodecError as exc:
            self._reject(item.key, exc.reason, str(exc).removeprefix(f"{exc.reason}: "))
            return
        if msg.frame != self.frame:
            self._reject(
                item.key, "wrong_frame", f"frame {msg.frame!r}, this estimator works in {self.frame!r}"
            )
            return
        target = self._targets.get(target_id)
        fresh = target is None
        smoother = make_smoother(self.smoother_config) if target is None else target.smoother
        try:
            current = smoother.update(msg.t, np.array([msg.x, msg.y]), sigma=msg.sigma, cov=msg.cov_matrix())
            predicted = smoother.predict(current.t + self.predict_dt_s)
        except EstimatorError as exc:
            self._reject(item.key, estimator_reason(exc), str(exc))
            return
        except RuntimeError as exc:
            # A numerical failure inside GTSAM may leave that smoother inconsistent: forget the target.
            self.counters.incr("internal_error")
            log.error(
                "estimator: target %s smoother failed (%s); it restarts at its next measurement",
                target_id,
                exc,
            )
            self._forget(target_id)
            return
        if target is None:
            target = self._new_target(target_id, smoother)
        self._targets.move_to_end(target_id)
        target.seq += 1
        self.counters.incr("accepted")
        belief = codecs.BeliefMsg(
            current=current,
            predicted=predicted,
            seq=target.seq,
            backend=smoother.backend,
            target_id=target_id,
        )
        target.publisher_belief.put(codecs.encode_belief(belief), encoding=codecs.BELIEF_ENCODING)
        target.publisher_odom.put(
            codecs.encode_odometry_cdr(current, frame_id=self.frame), encoding=codecs.ODOM_ENCODING
        )
        if fresh:
            log.info("estimator: tracking new target %s (t=%r)", target_id, current.t)

    def _new_target(self, target_id: str, smoother: Smoother) -> _Target:
        while len(self._targets) >= self.max_targets:
            old = next(iter(self._targets))
            log.info("estimator: forgetting least recently updated target %s", old)
            self._forget(old)
            self.counters.incr("targets_evicted")
        target = _Target(
            smoother=smoother,
            publisher_belief=self._session.declare_publisher(self.keys.belief(target_id)),
            publisher_odom=self._session.declare_publisher(self.keys.odom(target_id)),
        )
        self._targets[target_id] = target
        self._target_ids = tuple(self._targets)
        self.counters.incr("targets_created")
        return target

    def _forget(self, target_id: str) -> None:
        target = self._targets.pop(target_id, None)
        self._target_ids = tuple(self._targets)
        if target is not None:
            target.publisher_belief.undeclare()
            target.publisher_odom.undeclare()

    # ------------------------------------------------------------------ belief/at queries
    def _handle_query(self, query: Any) -> None:
        self.counters.incr("queries")
        try:
            belief = self._answer(str(query.key_expr), query.parameters)
        except CodecError as exc:
            self.counters.reject(exc.reason, prefix="queries_")
            log.warning("estimator: belief/at query %s rejected: %s", query.selector, exc)
            query.reply_err(codecs.encode_error(str(exc)), encoding="application/json")
        else:
            query.reply(
                str(query.key_expr), codecs.encode_belief_single(belief), encoding=codecs.BELIEF_ENCODING
            )
            self.counters.incr("queries_ok")
        finally:
            query.drop()  # finalize now, or the querier waits for its timeout

    def _answer(self, key: str, parameters: Any) -> Belief:
        target_id = self.keys.parse_target(key)
        if key != self.keys.belief_at(target_id):
            raise CodecError("bad_key", f"{key!r} is not a belief/at key")
        target = self._targets.get(target_id)
        if target is None or target.smoother.latest is None:
            raise CodecError("unknown_target", f"no belief of target {target_id!r}")
        raw = parameters.get("t")
        if raw is None:
            return target.smoother.latest
        t = parse_time_parameter(raw)
        try:
            return target.smoother.predict(t)
        except TimeOrderError as exc:
            raise CodecError("time_order", str(exc)) from None


def parse_time_parameter(raw: str) -> float:
    """The ``t`` query parameter as a finite float (decimal or exponent notation, as ``repr`` writes)."""
    text = str(raw).strip()
    if len(text) > 64:
        raise CodecError("bad_parameter", "t is too long")
    try:
        t = float(text)
    except ValueError:
        raise CodecError("bad_parameter", f"t={text!r} is not a number") from None
    if not math.isfinite(t):
        raise CodecError("bad_parameter", f"t={text!r} is not finite")
    return t
