"""The estimator node over real Zenoh sessions on loopback (explicit endpoints, scouting off).

Beliefs on the wire must equal a direct smoother's to the last bit, malformed traffic is counted and
leaves the smoother untouched, targets are independent, and belief/at answers or refuses clearly.
"""

from __future__ import annotations

import json
import queue
from typing import Any

import numpy as np
import pytest
from bridge_helpers import BeliefStream, position_publisher, put_position, query
from bridge_nodes import RunningNode, start_node
from bridge_strategies import same_bits

import estimator as estimator_pkg
from bridge.wire import codecs
from bridge.wire.codecs import PositionMsg
from bridge.wire.keys import Keys
from estimator import Smoother, SmootherConfig, make_smoother
from estimator.belief import Belief

KEYS = Keys()
#: The smoother inserts a late fix inside its window at its own time (else it refuses it as time_order).
IN_WINDOW_INSERTION = hasattr(estimator_pkg, "TooOldError")


def assert_same(a: Belief, b: Belief) -> None:
    assert same_bits(a.t, b.t) and same_bits(a.mean, b.mean) and same_bits(a.cov, b.cov)
    assert same_bits(a.prev_heading_rad, b.prev_heading_rad) and a.backend == b.backend and a.q_c == b.q_c


def track(n: int, seed: int = 0) -> list[PositionMsg]:
    """An object moving ~0.5 m/s with noisy positions at irregular times (some with a sigma override,
    some with an along-track covariance)."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.3, 1.5, n))
    out = []
    for i, ti in enumerate(t):
        sigma = 0.2 if i % 4 == 3 else None
        cov = (0.01 + 0.09 * 0.96, 0.09 * 0.196, 0.01 + 0.09 * 0.04) if i % 3 == 1 else None
        out.append(
            PositionMsg(
                t=float(ti),
                x=float(0.5 * ti + rng.normal(0, 0.1)),
                y=float(0.1 * ti),
                sigma=sigma,
                seq=i,
                cov=cov,
            )
        )
    return out


def apply(direct: Smoother, msg: PositionMsg, dt: float = 1.0) -> tuple[Belief, Belief]:
    cur = direct.update(msg.t, np.array([msg.x, msg.y]), sigma=msg.sigma, cov=msg.cov_matrix())
    return cur, direct.predict(cur.t + dt)


def test_beliefs_and_odometry_equal_a_direct_smoother_to_the_last_bit(
    estimator: RunningNode, client: Any
) -> None:
    beliefs, odoms = BeliefStream(client, KEYS), BeliefStream(client, KEYS, "odom")
    pub = position_publisher(client, KEYS, "ep1")
    direct = make_smoother(SmootherConfig())
    for i, msg in enumerate(track(15)):
        put_position(pub, msg)
        got = beliefs.next()
        cur, pred = apply(direct, msg)
        assert got.target_id == "ep1" and got.seq == i + 1 and got.backend == "isam2"
        assert_same(got.current, cur)
        assert_same(got.predicted, pred)
        assert got.predicted.t == cur.t + 1.0
        key, odom = odoms.next_raw()
        assert key == KEYS.odom("ep1") and odom == codecs.encode_odometry_cdr(cur)


def test_zenoh_estimator_port_sends_the_covariance_the_local_port_uses(
    estimator: RunningNode, client: Any
) -> None:
    """The episode's two estimator ports agree to the last bit with a per-measurement 2x2 covariance."""
    from bridge.clients import ZenohEstimatorPort
    from sim.local import LocalEstimator

    remote = ZenohEstimatorPort(client, KEYS, "aniso", timeout_s=5.0)
    local = LocalEstimator(SmootherConfig())
    local.start_episode("aniso")
    try:
        for k in range(6):
            h = np.array([np.cos(0.3 * k), np.sin(0.3 * k)])
            cov = 0.01 * np.eye(2) + 0.09 * np.outer(h, h)
            xy = np.array([0.5 * k, 0.05 * k * k])
            assert_same(remote.update(float(k), xy, 0.1, cov), local.update(float(k), xy, 0.1, cov))
        w = np.linalg.eigvalsh(local.belief_at(6.0).cov[:2, :2])
        assert w[1] > 1.5 * w[0]  # the anisotropy reached the belief
    finally:
        remote.close()


def test_cdr_positions_feed_the_same_smoother(estimator: RunningNode, client: Any) -> None:
    beliefs = BeliefStream(client, KEYS)
    pub = position_publisher(client, KEYS, "ros")
    direct = make_smoother(SmootherConfig())
    for msg in track(6, seed=1):
        put_position(pub, msg, cdr=True)
        wire = codecs.decode_position(codecs.encode_position_cdr(msg), codecs.POSITION_CDR_ENCODING)
        cur, pred = apply(direct, wire)  # the estimator sees the nanosecond-quantized time, default sigma
        got = beliefs.next()
        assert_same(got.current, cur)
        assert_same(got.predicted, pred)


def test_belief_at_predicts_and_refuses_clearly(estimator: RunningNode, client: Any) -> None:
    beliefs = BeliefStream(client, KEYS)
    pub = position_publisher(client, KEYS, "q")
    direct = make_smoother(SmootherConfig())
    for msg in track(5, seed=2):
        put_position(pub, msg)
        apply(direct, msg)
        beliefs.next()
    latest = direct.latest
    assert latest is not None
    for t in (latest.t, latest.t + 0.5, latest.t + 7.25):
        [(ok, payload)] = query(client, f"{KEYS.belief_at('q')}?t={t!r}")
        assert ok
        assert_same(codecs.decode_belief_single(payload), direct.predict(t))
    [(ok, payload)] = query(client, KEYS.belief_at("q"))  # no t: the latest belief
    assert ok and same_bits(codecs.decode_belief_single(payload).mean, latest.mean)
    cases = {
        f"{KEYS.belief_at('q')}?t={latest.t - 0.1!r}": "time_order",
        f"{KEYS.belief_at('nobody')}?t=1.0": "unknown_target",
        f"{KEYS.belief_at('q')}?t=soon": "bad_parameter",
        f"{KEYS.belief_at('q')}?t=nan": "bad_parameter",
        f"{KEYS.belief_at('*')}?t=1.0": "bad_key",
    }
    for selector, reason in cases.items():
        [(ok, payload)] = query(client, selector)
        assert not ok
        assert codecs.decode_error(payload).startswith(reason + ":")
    assert estimator.node.counters.rejected_by_reason("queries_") == {
        "time_order": 1,
        "unknown_target": 1,
        "bad_parameter": 2,
        "bad_key": 1,
    }
    # Queries never change the smoother: the next update is still what a query-free smoother gives.
    nxt = PositionMsg(t=latest.t + 1.0, x=3.0, y=0.5)
    put_position(pub, nxt)
    assert_same(beliefs.next().current, apply(direct, nxt)[0])


def test_malformed_traffic_is_counted_and_valid_traffic_still_processed(
    estimator: RunningNode, client: Any
) -> None:
    beliefs = BeliefStream(client, KEYS)
    pub = position_publisher(client, KEYS, "fz")
    rng = np.random.default_rng(3)
    garbage: list[tuple[bytes, str, str]] = [
        (b'{"t": NaN, "x": 1, "y": 2}', codecs.POSITION_JSON_ENCODING, "non_finite"),
        (b'{"t": 1, "x": 1}', codecs.POSITION_JSON_ENCODING, "missing_field"),
        (b'{"v": 9, "t": 1, "x": 1, "y": 2}', codecs.POSITION_JSON_ENCODING, "bad_version"),
        (b'{"t": 1, "x": 1, "y": 2, "frame": "map"}', codecs.POSITION_JSON_ENCODING, "wrong_frame"),
        (b"\x00\x01\x00\x00garbage", codecs.POSITION_CDR_ENCODING, "bad_cdr"),
        (b'{"t": 1, "x": 1, "y": 2}', "text/plain", "bad_encoding"),
        (bytes(rng.integers(0, 256, 64, dtype=np.uint8)), codecs.POSITION_JSON_ENCODING, "bad_encoding"),
        (b" " * (codecs.MAX_JSON_BYTES + 1), codecs.POSITION_JSON_ENCODING, "too_large"),
        (b'{"t": 1, "x": 1, "y": 2, "cov": [0.01, 0.02, 0.01]}', codecs.POSITION_JSON_ENCODING, "bad_value"),
    ]
    direct = make_smoother(SmootherConfig())
    valid = track(9, seed=4)
    for i, msg in enumerate(valid):
        payload, encoding, _ = garbage[i % len(garbage)]
        pub.put(payload, encoding=encoding)
        put_position(pub, msg)
        got = beliefs.next()
        cur, pred = apply(direct, msg)
        assert_same(got.current, cur)
        assert_same(got.predicted, pred)
        assert got.seq == i + 1  # seq counts accepted measurements only
    counts = estimator.node.counters
    assert counts["received"] == 18 and counts["accepted"] == 9 and counts["rejected"] == 9
    rejected = counts.rejected_by_reason()
    assert rejected["non_finite"] == 1 and rejected["missing_field"] == 1 and rejected["wrong_frame"] == 1
    assert rejected["too_large"] == 1 and rejected["bad_value"] == 1 and sum(rejected.values()) == 9


def test_garbage_on_a_new_target_creates_no_smoother(estimator: RunningNode, client: Any) -> None:
    pub = position_publisher(client, KEYS, "ghost")
    beliefs = BeliefStream(client, KEYS)
    pub.put(b"{}", encoding=codecs.POSITION_JSON_ENCODING)
    good = position_publisher(client, KEYS, "real")
    put_position(good, PositionMsg(t=1.0, x=0.0, y=0.0))
    assert beliefs.next().target_id == "real"
    status = json.loads(estimator.node.status_json())
    assert status["targets"] == ["real"] and status["counters"]["targets_created"] == 1


def test_two_targets_are_independent(estimator: RunningNode, client: Any) -> None:
    beliefs = BeliefStream(client, KEYS)
    pubs = {"a": position_publisher(client, KEYS, "a"), "b": position_publisher(client, KEYS, "b")}
    direct = {"a": make_smoother(SmootherConfig()), "b": make_smoother(SmootherConfig())}
    tracks = {
        "a": track(6, seed=5),
        "b": [PositionMsg(t=m.t + 100.0, x=-m.x, y=5.0 - m.y) for m in track(6, seed=6)],
    }
    for i in range(6):
        for tid in ("a", "b"):
            put_position(pubs[tid], tracks[tid][i])
            got = beliefs.next()
            assert got.target_id == tid and got.seq == i + 1
            assert_same(got.current, apply(direct[tid], tracks[tid][i])[0])


def test_time_going_backwards_is_rejected_and_counted(estimator: RunningNode, client: Any) -> None:
    beliefs = BeliefStream(client, KEYS)
    pub = position_publisher(client, KEYS, "tb")
    direct = make_smoother(SmootherConfig())
    for t in (0.0, 1.0, 2.0):
        msg = PositionMsg(t=t, x=0.5 * t, y=0.0)
        put_position(pub, msg)
        assert_same(beliefs.next().current, apply(direct, msg)[0])
    late = PositionMsg(t=1.5, x=0.76, y=0.01)
    put_position(pub, late)
    if IN_WINDOW_INSERTION:  # inserted at its own time: the belief at the latest time changes
        assert_same(beliefs.next().current, apply(direct, late)[0])
    else:
        beliefs.assert_empty()
        assert estimator.node.counters.rejected_by_reason() == {"time_order": 1}
    # Same time again = a second measurement of the latest state (two sources): accepted.
    for msg in (PositionMsg(t=2.0, x=1.02, y=0.01), PositionMsg(t=3.0, x=1.5, y=0.0)):
        put_position(pub, msg)
        assert_same(beliefs.next().current, apply(direct, msg)[0])


def test_status_is_published_and_liveliness_is_visible(endpoint: str) -> None:
    from bridge.net.session import ZenohSettings, open_session

    running = start_node(endpoint, status_period_s=0.1)
    try:
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            statuses: queue.Queue[bytes] = queue.Queue()
            session.declare_subscriber(
                KEYS.status("estimator", "test"), lambda s: statuses.put(s.payload.to_bytes())
            )
            snap = json.loads(statuses.get(timeout=5))
            assert snap["node"] == "estimator" and snap["node_id"] == "test" and snap["backend"] == "isam2"
            alive = [
                str(r.ok.key_expr)
                for r in session.liveliness().get(KEYS.alive("estimator", "*"), timeout=5)
                if r.ok
            ]
            assert alive == [KEYS.alive("estimator", "test")]
            events: queue.Queue[Any] = queue.Queue()
            session.liveliness().declare_subscriber(
                KEYS.alive("estimator", "*"), lambda s: events.put(s.kind)
            )
            running.stop()
            import zenoh

            assert events.get(timeout=5) == zenoh.SampleKind.DELETE  # the token goes with the node
    finally:
        if running.thread.is_alive():
            running.stop()


def test_node_settings_are_validated() -> None:
    from bridge.net.session import ZenohSettings
    from bridge.nodes.estimator import EstimatorNode
    from bridge.nodes.estimator_settings import EstimatorNodeConfig

    with pytest.raises(ValueError):
        EstimatorNodeConfig(predict_dt_s=float("nan"))
    with pytest.raises(ValueError):
        EstimatorNode(ZenohSettings(), SmootherConfig(), "bad/id")
    bad: list[dict[str, Any]] = [
        {"gate_p": 1.0},
        {"gate_p": 0.0},
        {"queue_size": 0},
        {"max_time_jump_s": float("inf")},
        {"min_sigma_m": 0.0},
        {"restart_after": 0},
        {"peer_wait_s": -1.0},
        {"track_timeout_s": float("nan")},
    ]
    for kw in bad:
        with pytest.raises(ValueError):
            EstimatorNodeConfig(**kw)
    node = EstimatorNode(ZenohSettings(), SmootherConfig(), "ok", EstimatorNodeConfig(gate_p=None))
    assert node.policy.threshold is None  # the gate may be off
    # the service's defaults are the command's: a backlog coalesced, a bounded wait for peers
    assert (EstimatorNodeConfig().coalesce_max, EstimatorNodeConfig().peer_wait_s) == (64, 2.0)


def test_kalman_backend_through_the_node(endpoint: str) -> None:
    from bridge.net.session import ZenohSettings, open_session

    cfg = SmootherConfig(backend="kalman", q_c=0.005, meas_sigma=0.15)
    running = start_node(endpoint, cfg, predict_dt_s=2.0)
    try:
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            beliefs = BeliefStream(session, KEYS)
            pub = position_publisher(session, KEYS, "k")
            direct = make_smoother(cfg)
            for msg in track(5, seed=8):
                put_position(pub, msg)
                got = beliefs.next()
                cur, pred = apply(direct, msg, dt=2.0)
                assert got.backend == "kalman" and got.predicted.t == cur.t + 2.0
                assert_same(got.current, cur)
                assert_same(got.predicted, pred)
    finally:
        running.stop()


def test_a_flood_of_random_garbage_is_counted_and_changes_nothing(
    estimator: RunningNode, client: Any
) -> None:
    beliefs = BeliefStream(client, KEYS)
    pub = position_publisher(client, KEYS, "flood")
    direct = make_smoother(SmootherConfig())
    first = PositionMsg(t=0.0, x=0.0, y=0.0)
    put_position(pub, first)
    assert_same(beliefs.next().current, apply(direct, first)[0])
    rng = np.random.default_rng(11)
    encodings = [codecs.POSITION_JSON_ENCODING, codecs.POSITION_CDR_ENCODING]
    for i in range(1000):
        pub.put(
            bytes(rng.integers(0, 256, int(rng.integers(0, 120)), dtype=np.uint8)), encoding=encodings[i % 2]
        )
    nxt = PositionMsg(t=1.0, x=0.5, y=0.0)
    put_position(pub, nxt)
    assert_same(beliefs.next(timeout=20).current, apply(direct, nxt)[0])
    counts = estimator.node.counters
    assert counts["received"] == 1002 and counts["accepted"] == 2 and counts["rejected"] == 1000


def test_a_restarted_estimator_is_found_again_by_the_connecting_side(endpoint: str) -> None:
    """The connect retry settings redial a restarted peer (the wait below is only a finiteness bound)."""
    from bridge.net.session import ZenohSettings, open_session

    first = start_node(endpoint)
    with open_session(ZenohSettings(connect=(endpoint,))) as session:
        beliefs = BeliefStream(session, KEYS)
        pub = position_publisher(session, KEYS, "rs")
        put_position(pub, PositionMsg(t=0.0, x=0.0, y=0.0))
        assert beliefs.next().seq == 1
        first.stop()
        second = start_node(endpoint)
        try:
            # Like a real source, keep publishing: samples sent before the redial completes are lost.
            got = None
            for k in range(100):
                put_position(pub, PositionMsg(t=1.0 + 0.1 * k, x=0.5, y=0.0))
                try:
                    got = beliefs.next(timeout=0.2)
                    break
                except queue.Empty:
                    continue
            assert got is not None, "the restarted estimator was never reached"
            assert got.seq == 1 and got.current.t >= 1.0  # a fresh node: the track restarts
        finally:
            second.stop()


def test_the_least_recently_active_idle_target_is_forgotten_beyond_max_targets(endpoint: str) -> None:
    import time

    from bridge.net.session import ZenohSettings, open_session

    running = start_node(endpoint, max_targets=2, track_timeout_s=0.3)
    try:
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            beliefs = BeliefStream(session, KEYS)
            pubs = {tid: position_publisher(session, KEYS, tid) for tid in ("e1", "e2", "e3")}
            for i, tid in enumerate(("e1", "e2", "e1", "e3")):  # e2 is idle at e3, e1 is not
                if i == 2:
                    time.sleep(0.5)
                put_position(pubs[tid], PositionMsg(t=float(i), x=0.0, y=0.0))
                assert beliefs.next().target_id == tid
            status = json.loads(running.node.status_json())
            assert status["targets"] == ["e1", "e3"] and status["counters"]["targets_evicted"] == 1
            [(ok, payload)] = query(session, f"{KEYS.belief_at('e2')}?t=10")
            assert not ok and codecs.decode_error(payload).startswith("unknown_target:")
    finally:
        running.stop()
