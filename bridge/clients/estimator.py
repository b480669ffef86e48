"""``EstimatorPort`` over Zenoh: fixes out on ``position``, map poses on ``pose``, beliefs back on ``belief``.

The episode loop cannot tell it from the in-process port: same calls, same results (bit-exact floats
on the wire). What only a network has is handled here:

- measurements go out through an advanced publisher (``bridge.clients.position_source``) whose cache
  holds the whole episode (up to ``cache_max_samples``), each with its ``seq``; the publisher waits
  until the service's subscriber is matched before its first sample;
- ``update`` / ``update_pose`` wait for the belief that follows exactly that measurement (the belief
  names its kind, ``t`` and ``seq``; from an estimator that does not, the one with the measurement's
  ``t``), with a timeout and a clear error. Poses go out through a second advanced publisher with its
  own ``seq`` numbers. While the estimator is lost (liveliness) it answers from the last belief predicted to
  ``t`` and logs it; when an estimator (re)appears it fetches the episode from the publisher's cache
  (its history for late joiners) and rebuilds the track, and the port waits for that rebuild (the
  belief of the last measurement) before it goes on. Nothing is sent twice: the estimator would
  refuse a repeated ``seq`` as a duplicate.
"""

from __future__ import annotations

import logging
import queue
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from bridge.errors import BridgeError, CodecError, EstimatorTimeoutError
from bridge.net.presence import Presence, error_text
from bridge.wire.keys import Keys

if TYPE_CHECKING:
    import numpy as np
    import zenoh

    from estimator.belief import Belief

log = logging.getLogger(__name__)


#: What a belief follows: ``(kind, t_s, seq)``, kind ``"position"`` or ``"pose"``.
_Ref = tuple[str, float, int]


@dataclass
class _Episode:
    target_id: str
    publisher: Any
    subscriber: Any
    pose_publisher: Any = None
    beliefs: queue.Queue[Any] = field(default_factory=queue.Queue)
    measurements: list[_Ref] = field(default_factory=list)  # in the order sent
    generation: int = 0
    last: Belief | None = None
    seq: int = 0
    pose_seq: int = 0


class ZenohEstimatorPort:
    """``EstimatorPort`` over Zenoh: fixes out on ``position``, map poses on ``pose``, beliefs back.

    ``source`` names this client in the pose messages it sends."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        target_id: str = "target0",
        timeout_s: float = 5.0,
        *,
        match_timeout_s: float = 10.0,
        sigma_m: float | None = None,
        cache_max_samples: int = 10_000,
        source: str = "",
    ) -> None:
        self.session = session
        self.source = source
        self.keys = keys
        self.timeout_s = timeout_s
        self.match_timeout_s = match_timeout_s
        self.sigma_m = sigma_m
        self.cache_max_samples = cache_max_samples
        self.presence = Presence(session, keys, "estimator")
        self.fallbacks = 0  # beliefs answered locally while the estimator was lost
        self._ep: _Episode | None = None
        self.start_episode(target_id)

    def start_episode(self, episode_id: str) -> None:
        self._close_episode()
        from bridge.clients.position_source import PositionSource
        from bridge.wire.codecs import POSITION_JSON_ENCODING
        from bridge.wire.pose import POSE_JSON_ENCODING

        # The source blocks on congestion (never drops) and caches the episode for a restarted estimator.
        pub = PositionSource(
            self.session,
            self.keys.position(episode_id),
            encoding=POSITION_JSON_ENCODING,
            cache_max_samples=self.cache_max_samples,
        )
        poses = PositionSource(
            self.session,
            self.keys.pose(episode_id),
            encoding=POSE_JSON_ENCODING,
            cache_max_samples=self.cache_max_samples,
        )
        ep = _Episode(
            target_id=episode_id,
            publisher=pub,
            subscriber=None,
            pose_publisher=poses,
            generation=self.presence.generation,
        )
        ep.subscriber = self.session.declare_subscriber(self.keys.belief(episode_id), ep.beliefs.put)
        self._ep = ep

    def update(
        self, t_s: float, xy: np.ndarray, sigma_m: float | None = None, cov: np.ndarray | None = None
    ) -> Belief:
        """Publish the measurement (``cov`` (2, 2) goes out as ``[xx, (xy + yx) / 2, yy]``, which is the
        matrix the in-process smoother uses after symmetrizing) and wait for its belief."""
        import numpy

        from bridge.wire.codecs import PositionMsg, encode_position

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
        ref = ("position", float(t_s), ep.seq)
        ep.seq += 1
        return self._publish(ep, ep.publisher, ref, payload)

    def update_pose(self, t_s: float, pose_xyyaw: np.ndarray, cov3: np.ndarray) -> Belief:
        """Publish a map-pose measurement (``cov3`` (3, 3) goes out as its 6 unique entries, off-diagonals
        averaged: the matrix the in-process smoother uses after symmetrizing) and wait for its belief."""
        import numpy

        from bridge.wire.pose import PoseMsg, cov_entries, encode_pose

        ep = self._episode()
        pose = numpy.asarray(pose_xyyaw, dtype=float)
        if pose.shape != (3,):
            raise CodecError("bad_shape", f"pose must have shape (3,), got {pose.shape}")
        msg = PoseMsg(
            t=float(t_s), x=float(pose[0]), y=float(pose[1]), yaw=float(pose[2]), cov=cov_entries(cov3),
            source=self.source, seq=ep.pose_seq,
        )
        payload = encode_pose(msg)
        ref = ("pose", float(t_s), ep.pose_seq)
        ep.pose_seq += 1
        return self._publish(ep, ep.pose_publisher, ref, payload)

    def _publish(self, ep: _Episode, pub: Any, ref: _Ref, payload: bytes) -> Belief:
        ep.measurements.append(ref)
        t_s = ref[1]
        if not self.presence.alive:
            pub.put(payload)  # into the cache: a restarted estimator fetches it
            return self._fallback(ep, t_s, "estimator lost")
        if ep.generation != self.presence.generation:
            self._await_rebuild(ep, upto=len(ep.measurements) - 1)
        return self._send(ep, pub, payload, ref)

    def belief_at(self, t_s: float) -> Belief:
        from bridge.wire.codecs import decode_belief_single

        ep = self._episode()
        reason = "estimator lost"
        if self.presence.alive:
            if ep.generation != self.presence.generation and ep.measurements:
                self._await_rebuild(ep, upto=len(ep.measurements))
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

    def _send(self, ep: _Episode, pub: Any, payload: bytes, ref: _Ref) -> Belief:
        """Publish one measurement and wait for the belief that follows it."""
        if not pub.wait_matched(self.match_timeout_s):
            raise EstimatorTimeoutError(
                f"no estimator subscribes to {pub.key} after {self.match_timeout_s:.1f} s"
            )
        pub.put(payload)
        t_s = ref[1]
        belief = self._wait_belief(ep, ref)
        if belief is None:
            if not self.presence.alive:
                return self._fallback(ep, t_s, "estimator lost while waiting")
            raise EstimatorTimeoutError(
                f"no belief for target {ep.target_id} at t={t_s!r} within {self.timeout_s:.1f} s "
                f"(estimator alive but silent)"
            )
        ep.last = belief
        return belief

    def _await_rebuild(self, ep: _Episode, upto: int) -> None:
        """A (re)started estimator fetches the first ``upto`` measurements of the episode from the
        publisher's cache; wait (bounded) for the belief of the last of them, so the next answer comes
        from the rebuilt track. Gives up quietly at the timeout (the estimator then starts afresh)."""
        ep.generation = self.presence.generation
        if upto <= 0:
            return
        log.warning(
            "estimator (re)appeared: waiting for it to rebuild %s from the %d cached measurement(s)",
            ep.target_id,
            upto,
        )
        if not ep.publisher.wait_matched(self.match_timeout_s):
            return
        belief = self._wait_belief(ep, ep.measurements[upto - 1])
        if belief is not None:
            ep.last = belief
        else:
            log.warning("estimator port: no rebuilt belief of %s within %.1f s", ep.target_id, self.timeout_s)

    def _wait_belief(self, ep: _Episode, ref: _Ref) -> Belief | None:
        from bridge.wire.codecs import decode_belief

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
            if msg.target_id != ep.target_id:
                continue
            if msg.measurement == ref or (msg.measurement is None and msg.current.t == ref[1]):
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
            self._ep.publisher.close()
            self._ep.pose_publisher.close()
            self._ep = None
