"""Zenoh implementations of the episode ports (``sim.ports.EstimatorPort`` / ``PlannerPort``).

The episode loop cannot tell them from the in-process ports: same calls, same results (bit-exact
floats on the wire). What only a network has is handled here:

- a publisher waits until the service's subscriber is matched before its first sample, so nothing
  sent while the service is still starting is lost;
- ``update`` waits for the belief with exactly the measurement's ``t`` on the belief stream (timeout,
  clear error). While the estimator is lost (liveliness) it answers from the last belief predicted to
  ``t`` and logs it; when an estimator (re)appears, every measurement of the episode is sent again in
  order, so a restarted estimator rebuilds the track;
- ``plan`` queries with a timeout and retries, and raises ``PlanTimeoutError`` after the last one; a
  refusal by the planner (``PlanRemoteError``) is raised at once. When a planner (re)appears, the
  episode's frames are sent again: the ones the estimator can still place in the object frame (at its
  latest time) are fused, older ones are dropped by the planner (counted), so a restarted planner's map
  starts again from the most recent frame. The plan query's attachment ``frames=<n>`` (frames sent
  this episode) lets the planner fuse all of them before it plans.
"""

from __future__ import annotations

import logging
import queue
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from bridge.errors import BridgeError, CodecError, PlanRemoteError
from bridge.keys import Keys
from bridge.presence import Presence, error_text, wait_matched

if TYPE_CHECKING:
    import numpy as np
    import zenoh

    from estimator.belief import Belief
    from planner import PlanResult
    from sim.ports import DepthFrame, PlanRequest

log = logging.getLogger(__name__)


class BridgeTimeoutError(BridgeError, TimeoutError):
    """A service did not answer in time."""


class EstimatorTimeoutError(BridgeTimeoutError):
    """No belief came back for a measurement."""


class PlanTimeoutError(BridgeTimeoutError):
    """The plan query had no answer after every retry."""


@dataclass
class _Episode:
    target_id: str
    publisher: Any
    subscriber: Any
    beliefs: queue.Queue[Any] = field(default_factory=queue.Queue)
    measurements: list[tuple[float, bytes]] = field(default_factory=list)  # (t_s, payload)
    generation: int = 0
    last: Belief | None = None
    seq: int = 0


class ZenohEstimatorPort:
    """``EstimatorPort`` over Zenoh: measurements out on ``position``, beliefs back on ``belief``."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        target_id: str = "target0",
        timeout_s: float = 5.0,
        *,
        match_timeout_s: float = 10.0,
        sigma_m: float | None = None,
    ) -> None:
        self.session = session
        self.keys = keys
        self.timeout_s = timeout_s
        self.match_timeout_s = match_timeout_s
        self.sigma_m = sigma_m
        self.presence = Presence(session, keys, "estimator")
        self.fallbacks = 0  # beliefs answered locally while the estimator was lost
        self._ep: _Episode | None = None
        self.start_episode(target_id)

    def start_episode(self, episode_id: str) -> None:
        self._close_episode()
        import zenoh

        from bridge.codecs import POSITION_JSON_ENCODING

        # BLOCK: a measurement must never be dropped on a full queue (the default drops).
        pub = self.session.declare_publisher(
            self.keys.position(episode_id),
            encoding=POSITION_JSON_ENCODING,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        ep = _Episode(
            target_id=episode_id, publisher=pub, subscriber=None, generation=self.presence.generation
        )
        ep.subscriber = self.session.declare_subscriber(self.keys.belief(episode_id), ep.beliefs.put)
        self._ep = ep

    def update(
        self, t_s: float, xy: np.ndarray, sigma_m: float | None = None, cov: np.ndarray | None = None
    ) -> Belief:
        """Publish the measurement (``cov`` (2, 2) goes out as ``[xx, (xy + yx) / 2, yy]``, which is the
        matrix the in-process smoother uses after symmetrizing) and wait for its belief."""
        import numpy

        from bridge.codecs import PositionMsg, encode_position

        ep = self._episode()
        sigma = self.sigma_m if sigma_m is None else sigma_m
        wire_cov = None
        if cov is not None:
            c = numpy.asarray(cov, dtype=float)
            if c.shape != (2, 2):
                raise CodecError("bad_shape", f"cov must have shape (2, 2), got {c.shape}")
            wire_cov = (float(c[0, 0]), float(0.5 * (c[0, 1] + c[1, 0])), float(c[1, 1]))
        msg = PositionMsg(
            t=float(t_s),
            x=float(xy[0]),
            y=float(xy[1]),
            sigma=None if sigma is None else float(sigma),
            seq=ep.seq,
            frame="world",
            cov=wire_cov,
        )
        payload = encode_position(msg)
        ep.seq += 1
        ep.measurements.append((float(t_s), payload))
        if not self.presence.alive:
            return self._fallback(ep, t_s, "estimator lost")
        if ep.generation != self.presence.generation:
            belief = self._resync(ep)  # sends this measurement too
            if belief is not None:
                return belief
            if not self.presence.alive:
                return self._fallback(ep, t_s, "estimator lost while resending")
            raise EstimatorTimeoutError(f"no belief for target {ep.target_id} at t={t_s!r} after resending")
        return self._send(ep, [payload], float(t_s))

    def belief_at(self, t_s: float) -> Belief:
        from bridge.codecs import decode_belief_single

        ep = self._episode()
        reason = "estimator lost"
        if self.presence.alive:
            if ep.generation != self.presence.generation and ep.measurements:
                self._resync(ep)
            reason = "no reply"
            selector = f"{self.keys.belief_at(ep.target_id)}?t={float(t_s)!r}"
            for reply in self.session.get(selector, timeout=self.timeout_s):
                if reply.ok is not None:
                    return decode_belief_single(reply.ok.payload.to_bytes())
                if reply.err is not None:
                    reason = error_text(reply.err.payload.to_bytes())
        if ep.last is not None and t_s >= ep.last.t:
            return self._fallback(ep, t_s, reason)
        raise EstimatorTimeoutError(f"belief of {ep.target_id} at t={t_s!r} unavailable: {reason}")

    def close(self) -> None:
        self._close_episode()
        self.presence.close()

    # -- internals -----------------------------------------------------------------------------------
    def _episode(self) -> _Episode:
        if self._ep is None:
            raise BridgeError("estimator port is closed")
        return self._ep

    def _send(self, ep: _Episode, payloads: list[bytes], t_s: float) -> Belief:
        """Publish measurements and wait for the belief with ``t == t_s``."""
        if not wait_matched(ep.publisher, self.match_timeout_s):
            raise EstimatorTimeoutError(
                f"no estimator subscribes to {self.keys.position(ep.target_id)} "
                f"after {self.match_timeout_s:.1f} s"
            )
        for p in payloads:
            ep.publisher.put(p)
        belief = self._wait_belief(ep, t_s)
        if belief is None:
            if not self.presence.alive:
                return self._fallback(ep, t_s, "estimator lost while waiting")
            raise EstimatorTimeoutError(
                f"no belief for target {ep.target_id} at t={t_s!r} within {self.timeout_s:.1f} s "
                f"(estimator alive but silent)"
            )
        ep.last = belief
        return belief

    def _resync(self, ep: _Episode) -> Belief | None:
        """A (re)started estimator: send every measurement of the episode so it rebuilds the track.

        Returns the belief of the last one, or None if none came (an estimator that already had
        them rejects them all as out of order)."""
        log.warning(
            "estimator (re)appeared: sending the %d measurements of %s again",
            len(ep.measurements),
            ep.target_id,
        )
        ep.generation = self.presence.generation
        if not wait_matched(ep.publisher, self.match_timeout_s):
            return None
        for _, p in ep.measurements:
            ep.publisher.put(p)
        belief = self._wait_belief(ep, ep.measurements[-1][0])
        if belief is not None:
            ep.last = belief
        return belief

    def _wait_belief(self, ep: _Episode, t_s: float) -> Belief | None:
        from bridge.codecs import decode_belief

        deadline = time.monotonic() + self.timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                sample = ep.beliefs.get(timeout=min(left, 0.1))
            except queue.Empty:
                if not self.presence.alive:
                    return None
                continue
            try:
                msg = decode_belief(sample.payload.to_bytes())
            except CodecError as exc:
                log.warning("estimator port: ignored a bad belief payload: %s", exc)
                continue
            if msg.target_id == ep.target_id and msg.current.t == t_s:
                return msg.current
        return None

    def _fallback(self, ep: _Episode, t_s: float, reason: str) -> Belief:
        if ep.last is None:
            raise EstimatorTimeoutError(
                f"no belief of {ep.target_id} at t={t_s!r}: {reason}, and none before"
            )
        self.fallbacks += 1
        log.warning(
            "estimator port: %s; using the last belief (t=%r) predicted to t=%r", reason, ep.last.t, t_s
        )
        return ep.last.predict(float(t_s)) if t_s >= ep.last.t else ep.last

    def _close_episode(self) -> None:
        if self._ep is not None:
            self._ep.subscriber.undeclare()
            self._ep.publisher.undeclare()
            self._ep = None


@dataclass
class PlanAttempt:
    """One plan query as the client saw it (for reports and fault tests)."""

    iteration: int
    attempts: int
    degraded: bool
    reason: str
    latency_s: float


class ZenohPlannerPort:
    """``PlannerPort`` over Zenoh: frames out on ``depth``, plans from the ``plan`` queryable."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        robot_id: str = "robot0",
        timeout_s: float = 10.0,
        retries: int = 3,
        *,
        retry_backoff_s: float = 0.5,
        match_timeout_s: float = 10.0,
    ) -> None:
        if retries < 0 or timeout_s <= 0:
            raise BridgeError(
                f"planner port needs retries >= 0 and timeout_s > 0, got {retries}, {timeout_s}"
            )
        self.session = session
        self.keys = keys
        self.timeout_s = timeout_s
        self.retries = retries
        self.retry_backoff_s = retry_backoff_s
        self.match_timeout_s = match_timeout_s
        self.presence = Presence(session, keys, "planner")
        self.log: list[PlanAttempt] = []
        self.robot_id = robot_id
        self._publisher: Any = None
        self._frames: list[bytes] = []
        self._generation = 0
        self.start_episode(robot_id)

    def start_episode(self, episode_id: str) -> None:
        if self._publisher is not None:
            self._publisher.undeclare()
        self.robot_id = episode_id
        import zenoh

        from bridge.codecs import DEPTH_ENCODING

        # BLOCK: a dropped frame would change the map (the default congestion control drops).
        self._publisher = self.session.declare_publisher(
            self.keys.depth(episode_id),
            encoding=DEPTH_ENCODING,
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        self._frames = []
        self._generation = self.presence.generation

    def integrate(self, frame: DepthFrame) -> None:
        from bridge.codecs import encode_depth

        payload = encode_depth(frame)
        self._frames.append(payload)  # kept: a restarted planner gets the episode's frames again
        if self._sync_frames():
            return
        if not self.presence.alive or not wait_matched(self._publisher, self.match_timeout_s):
            log.warning(
                "planner port: no planner subscribes to %s; frame t=%r kept for resending",
                self.keys.depth(self.robot_id),
                frame.t_s,
            )
            return
        self._publisher.put(payload)

    def plan(self, request: PlanRequest) -> PlanResult:
        from bridge.codecs import decode_error, decode_plan_reply, encode_plan_request

        payload = encode_plan_request(request, self.robot_id)
        t0 = time.monotonic()
        reason = ""
        for attempt in range(1, self.retries + 2):
            result_payload, err_payload = self._query(payload)
            if result_payload is not None:
                result = decode_plan_reply(result_payload)
                self.log.append(
                    PlanAttempt(
                        request.iteration,
                        attempt,
                        bool(result.degraded),
                        str(result.degraded_reason),
                        time.monotonic() - t0,
                    )
                )
                return result
            if err_payload is not None:
                try:
                    remote_reason = decode_error(err_payload)
                except CodecError:
                    # Not the planner's error payload: zenoh's own (e.g. "Timeout"); worth a retry.
                    reason = "query error: " + err_payload.decode("utf-8", "replace")[:120]
                else:
                    raise PlanRemoteError(remote_reason)  # the planner refused this request: no retry
            else:
                reason = "no planner answered"
            log.warning(
                "plan query %s (iteration %d) failed within %.1f s: %s (attempt %d of %d)",
                self.keys.plan(self.robot_id),
                request.iteration,
                self.timeout_s,
                reason,
                attempt,
                self.retries + 1,
            )
            if attempt <= self.retries:
                # A planner being restarted needs a moment; waiting for its token avoids spending a
                # whole timeout on a query nobody can receive.
                self.presence.wait_alive(self.retry_backoff_s)
        raise PlanTimeoutError(
            f"plan query {self.keys.plan(self.robot_id)} (iteration {request.iteration}) unanswered after "
            f"{self.retries + 1} attempts of {self.timeout_s:.1f} s: {reason}"
        )

    def close(self) -> None:
        if self._publisher is not None:
            self._publisher.undeclare()
            self._publisher = None
        self.presence.close()

    def _query(self, payload: bytes) -> tuple[bytes | None, bytes | None]:
        """``(reply payload, None)``, ``(None, error payload)`` or ``(None, None)`` when nobody answered."""
        if not self.presence.alive:
            self.presence.wait_alive(min(self.timeout_s, 2.0))
        self._sync_frames()  # a restarted planner gets the frames before the query that counts them
        # The attachment says how many frames were sent, so the planner fuses all of them first.
        attachment = f"frames={len(self._frames)}".encode()
        for reply in self.session.get(
            self.keys.plan(self.robot_id), payload=payload, attachment=attachment, timeout=self.timeout_s
        ):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes(), None
            if reply.err is not None:
                return None, reply.err.payload.to_bytes()
        return None, None

    def _sync_frames(self) -> bool:
        """If a planner (re)appeared since the frames were sent, send every frame of the episode to it.

        True when the history was sent (the newest frame included)."""
        if self._generation == self.presence.generation or not self.presence.alive:
            return False
        if not wait_matched(self._publisher, self.match_timeout_s):
            return False
        self._generation = self.presence.generation
        if self._frames:
            log.warning(
                "planner (re)appeared: sending the %d frames of %s again", len(self._frames), self.robot_id
            )
        for p in self._frames:
            self._publisher.put(p)
        return True
