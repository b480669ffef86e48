"""Field probes against the estimator service over real Zenoh sessions: each bad input a field team
tried is refused with its reason and a counter, and the track goes on exactly as if it never came.

"Exactly" is checked bit for bit against a direct smoother fed only the valid fixes.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from typing import Any

import numpy as np
import pytest
from bridge_helpers import BeliefStream, position_publisher, put_position, query
from bridge_nodes import RunningNode, start_node
from bridge_strategies import same_bits

from bridge.clients.position_source import PositionSource
from bridge.net.session import ZenohSettings, open_session
from bridge.wire import codecs
from bridge.wire.codecs import PositionMsg
from bridge.wire.keys import Keys
from estimator import Smoother, SmootherConfig, make_smoother

KEYS = Keys()


def walk(n: int, t0: float = 0.0, dt: float = 0.1, seed: int = 0) -> list[PositionMsg]:
    """A target at 0.5 m/s with bounded noise (never near the gate), fixes numbered from 0."""
    rng = np.random.default_rng(seed)
    noise = np.clip(rng.normal(0.0, 0.1, (n, 2)), -0.2, 0.2)
    return [PositionMsg(t=t0 + k * dt, x=0.05 * k + noise[k, 0], y=noise[k, 1], seq=k) for k in range(n)]


def feed(direct: Smoother, msg: PositionMsg) -> Any:
    return direct.update(msg.t, np.array([msg.x, msg.y]), sigma=msg.sigma, cov=msg.cov_matrix())


def same(a: Any, b: Any) -> bool:
    return bool(same_bits(a.t, b.t) and same_bits(a.mean, b.mean) and same_bits(a.cov, b.cov))


def test_one_fix_an_hour_ahead_is_refused_and_the_track_goes_on(estimator: RunningNode, client: Any) -> None:
    beliefs, pub, direct = (
        BeliefStream(client, KEYS),
        position_publisher(client, KEYS, "clk"),
        make_smoother(SmootherConfig()),
    )
    good = walk(20)
    for k, msg in enumerate(good):
        if k == 10:
            put_position(pub, PositionMsg(t=msg.t + 3600.0, x=msg.x, y=msg.y, seq=1000))
        put_position(pub, msg)
        assert same(beliefs.next().current, feed(direct, msg))
    beliefs.assert_empty()
    assert estimator.node.counters.rejected_by_reason() == {"time_jump": 1}


def test_three_consistent_jumped_fixes_restart_the_track(estimator: RunningNode, client: Any) -> None:
    beliefs, pub = BeliefStream(client, KEYS), position_publisher(client, KEYS, "jump")
    for msg in walk(10):
        put_position(pub, msg)
        beliefs.next()
    # The source's clock really jumped an hour ahead: a fresh track from the jumped fixes.
    jumped = [PositionMsg(t=3600.0 + m.t, x=m.x, y=m.y, seq=100 + k) for k, m in enumerate(walk(5, t0=1.0))]
    for msg in jumped[:2]:
        put_position(pub, msg)
    beliefs.assert_empty()
    put_position(pub, jumped[2])
    restarted = beliefs.next()
    fresh = make_smoother(SmootherConfig())
    for msg in jumped[:3]:
        expect = feed(fresh, msg)
    assert same(restarted.current, expect) and restarted.seq == 11
    put_position(pub, jumped[3])
    assert same(beliefs.next().current, feed(fresh, jumped[3]))
    c = estimator.node.counters
    assert c["track_restart"] == 1 and c.rejected_by_reason() == {"time_jump": 2}


def test_a_time_past_the_ros_stamp_range_is_refused_before_the_smoother(
    estimator: RunningNode, client: Any
) -> None:
    beliefs, pub, direct = (
        BeliefStream(client, KEYS),
        position_publisher(client, KEYS, "t3e9"),
        make_smoother(SmootherConfig()),
    )
    for msg in walk(5):
        put_position(pub, msg)
        assert same(beliefs.next().current, feed(direct, msg))
    for t in (3e9, 1e11):
        put_position(pub, PositionMsg(t=t, x=0.0, y=0.0))
    for msg in walk(10)[5:]:
        put_position(pub, msg)
        assert same(beliefs.next().current, feed(direct, msg))
    c = estimator.node.counters
    assert c.rejected_by_reason() == {"out_of_range": 2} and c["internal_error"] == 0
    # A first fix at 3e9 creates no track either.
    other = position_publisher(client, KEYS, "late-clock")
    put_position(other, PositionMsg(t=3e9, x=0.0, y=0.0))
    beliefs.assert_empty()
    assert "late-clock" not in json.loads(estimator.node.status_json())["targets"]


def test_a_sigma_below_the_floor_changes_nothing(estimator: RunningNode, client: Any) -> None:
    beliefs, pub, direct = (
        BeliefStream(client, KEYS),
        position_publisher(client, KEYS, "tiny"),
        make_smoother(SmootherConfig()),
    )
    msgs = walk(12)
    for k, msg in enumerate(msgs):
        if k == 6:
            put_position(pub, PositionMsg(t=msg.t, x=msg.x, y=msg.y, sigma=1e-200))
            put_position(pub, PositionMsg(t=msg.t, x=msg.x, y=msg.y, cov=(1e-20, 0.0, 1e-20)))
        put_position(pub, msg)
        got = beliefs.next()
        assert same(got.current, feed(direct, msg)) and got.seq == k + 1  # never forgotten
    assert estimator.node.counters.rejected_by_reason() == {"sigma_floor": 2}


@pytest.mark.parametrize("advanced", [False, True], ids=["plain-publisher", "advanced-publisher"])
def test_the_same_seq_five_times_is_fused_once(estimator: RunningNode, client: Any, advanced: bool) -> None:
    beliefs, direct = BeliefStream(client, KEYS), make_smoother(SmootherConfig())
    tid = f"dup{int(advanced)}"
    if advanced:
        src = PositionSource(client, KEYS.position(tid), encoding=codecs.POSITION_JSON_ENCODING)
        assert src.wait_matched(5.0)
        put = lambda m: src.put(codecs.encode_position(m))  # noqa: E731
    else:
        pub = position_publisher(client, KEYS, tid)
        put = lambda m: put_position(pub, m)  # noqa: E731
    for k, msg in enumerate(walk(8)):
        for _ in range(5 if k == 4 else 1):
            put(msg)
        assert same(beliefs.next().current, feed(direct, msg))
    beliefs.assert_empty()
    c = estimator.node.counters
    assert c.rejected_by_reason() == {"duplicate": 4} and c["missed"] == 0
    if advanced:
        src.close()


def test_an_outlier_at_1e9_is_gated_and_the_estimate_is_untouched(
    estimator: RunningNode, client: Any
) -> None:
    beliefs, pub, direct = (
        BeliefStream(client, KEYS),
        position_publisher(client, KEYS, "out"),
        make_smoother(SmootherConfig()),
    )
    msgs = walk(15)
    for k, msg in enumerate(msgs):
        if k == 8:
            put_position(pub, PositionMsg(t=msg.t - 0.05, x=1e9, y=0.0))
        put_position(pub, msg)
        got = beliefs.next()
        assert same(got.current, feed(direct, msg))  # the very next fix is as if it never came
        assert abs(got.current.mean[2]) < 5.0  # no 2e8 m/s speed
    assert estimator.node.counters.rejected_by_reason() == {"outlier": 1}


def test_belief_at_an_unusable_time_gets_an_error_reply(estimator: RunningNode, client: Any) -> None:
    beliefs, pub = BeliefStream(client, KEYS), position_publisher(client, KEYS, "bq")
    for msg in walk(3):
        put_position(pub, msg)
        beliefs.next()
    cases = {
        "1e200": "out_of_range",
        "nan": "bad_parameter",
        "inf": "bad_parameter",
        "-1": "bad_parameter",
        "-inf": "bad_parameter",
        "1e308": "out_of_range",
    }
    for t, reason in cases.items():
        [(ok, payload)] = query(client, f"{KEYS.belief_at('bq')}?t={t}")
        assert not ok and codecs.decode_error(payload).startswith(reason + ":"), (t, payload)
    [(ok, _)] = query(client, f"{KEYS.belief_at('bq')}?t=100")
    assert ok
    assert estimator.node.counters["internal_error"] == 0


def test_5000_bad_messages_are_all_counted_but_log_a_bounded_number_of_lines(
    endpoint: str, caplog: pytest.LogCaptureFixture
) -> None:
    running = start_node(endpoint)
    try:
        with (
            caplog.at_level(logging.WARNING, logger="bridge.nodes.estimator"),
            open_session(ZenohSettings(connect=(endpoint,))) as session,
        ):
            beliefs, pub = BeliefStream(session, KEYS), position_publisher(session, KEYS, "flood")
            for i in range(5000):
                pub.put(b'{"t": 1, "x": 1}' if i % 2 else b"garbage", encoding=codecs.POSITION_JSON_ENCODING)
            put_position(pub, PositionMsg(t=0.0, x=0.0, y=0.0))
            assert beliefs.next(timeout=30).target_id == "flood"  # processed after all 5000
        c = running.node.counters
        assert c["rejected"] == 5000 and c["accepted"] == 1
    finally:
        running.stop()
    lines = [
        r for r in caplog.records if r.levelno >= logging.WARNING and r.name.startswith("bridge.nodes.est")
    ]
    assert 2 <= len(lines) <= 20, len(lines)


def test_a_burst_of_300_new_ids_does_not_evict_a_live_track(endpoint: str) -> None:
    running = start_node(endpoint, max_targets=256, track_timeout_s=30.0)
    try:
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            beliefs = BeliefStream(session, KEYS)
            live, direct = position_publisher(session, KEYS, "live"), make_smoother(SmootherConfig())
            msgs = walk(40)
            put_position(live, msgs[0])
            assert same(beliefs.next().current, feed(direct, msgs[0]))
            payload = codecs.encode_position(PositionMsg(t=1.0, x=0.0, y=0.0))
            for i in range(300):
                session.put(KEYS.position(f"n{i}"), payload, encoding=codecs.POSITION_JSON_ENCODING)
            for msg in msgs[1:]:
                put_position(live, msg)
            got = [m for m in (beliefs.next(timeout=20) for _ in range(255 + 39)) if m.target_id == "live"]
            assert len(got) == 39 and same(got[-1].current, [feed(direct, m) for m in msgs[1:]][-1])
        status = json.loads(running.node.status_json())
        assert "live" in status["targets"] and len(status["targets"]) == 256
        c = running.node.counters
        assert c.rejected_by_reason() == {"too_many_targets": 45} and c["targets_evicted"] == 0
    finally:
        running.stop()


@pytest.mark.parametrize("coalesce_max", [1, 64], ids=["belief-per-fix", "coalesced"])
def test_overload_displaces_the_oldest_fixes_never_the_newest(endpoint: str, coalesce_max: int) -> None:
    """10 targets x 200 fixes arrive while the loop is held (a frozen service): the newest are processed,
    the oldest are dropped and counted (none counted missed), and no belief goes back in time."""
    # history off: the inbox's own displacement rule alone (with cache recovery a burst that arrives while
    # a source is being recovered is held and handed over as room frees: tests/bridge/test_cache_recovery.py)
    running = start_node(endpoint, queue_size=200, coalesce_max=coalesce_max, history=False)
    node, release = running.node, threading.Event()
    original = node._inbox.get

    def held_get(timeout_s: float) -> Any:
        release.wait(30.0)
        return original(timeout_s)

    node._inbox.get = held_get  # type: ignore[method-assign]
    time.sleep(0.2)  # the loop's get already in flight (<= 50 ms) returns before the first fix is sent
    try:
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            beliefs = BeliefStream(session, KEYS)
            sources = [
                PositionSource(session, KEYS.position(f"o{j}"), encoding=codecs.POSITION_JSON_ENCODING)
                for j in range(10)
            ]
            assert all(s.wait_matched(5.0) for s in sources)
            tracks = [walk(200, seed=j) for j in range(10)]
            for k in range(200):
                for j, s in enumerate(sources):
                    s.put(codecs.encode_position(tracks[j][k]))
            deadline = time.monotonic() + 10.0
            while len(node._inbox) < 200 and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.3)  # the last samples reach the inbox
            release.set()
            last: dict[str, float] = {}
            while len(last) < 10 or any(last[f"o{j}"] < tracks[j][-1].t for j in range(10)):
                b = beliefs.next(timeout=20)
                assert b.current.t >= last.get(b.target_id, -1.0)  # never older than one published
                last[b.target_id] = b.current.t
            c = node.counters
            assert c["received"] == 2000 and c["dropped_oldest"] == 1800 and c["accepted"] == 200
            assert c["missed"] == 0 and c["dropped_undecoded"] == 0
            assert (c["coalesced"] > 0) == (coalesce_max > 1)
            for s in sources:
                s.close()
    finally:
        release.set()
        running.stop()


def test_a_failure_after_the_checks_publishes_nothing_and_keeps_the_track(
    estimator: RunningNode, client: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An output that cannot be encoded (injected here) after the smoother moved: one line, a counter, no
    belief for that fix, and the track is rebuilt from its recent fixes instead of being forgotten."""
    import bridge.nodes.estimator_outputs as fixes_mod

    real = codecs.encode_odometry_cdr

    def flaky(b: Any, frame_id: str = "world") -> bytes:
        if b.t == 0.5:
            raise RuntimeError("injected encoding failure")
        return real(b, frame_id=frame_id)

    monkeypatch.setattr(fixes_mod.codecs, "encode_odometry_cdr", flaky)
    beliefs, pub = BeliefStream(client, KEYS), position_publisher(client, KEYS, "txn")
    msgs = walk(12)
    for msg in msgs:
        put_position(pub, msg)
    got = [beliefs.next() for _ in range(11)]
    beliefs.assert_empty()
    assert [b.current.t for b in got] == [m.t for m in msgs if m.t != 0.5]
    assert [b.seq for b in got] == list(range(1, 12))  # the track was never forgotten
    rebuilt = make_smoother(SmootherConfig())
    for m in msgs:
        if m.t != 0.5:
            expect = feed(rebuilt, m)
    assert np.allclose(got[-1].current.mean, expect.mean, atol=1e-9)  # the failed fix left no trace
    c = estimator.node.counters
    assert c["internal_error"] == 1 and c["track_rebuilt"] == 1 and c["accepted"] == 11


IN_WINDOW = hasattr(__import__("estimator"), "TooOldError")
needs_insertion = pytest.mark.skipif(
    not IN_WINDOW, reason="the smoother has no in-window insertion yet (estimator.TooOldError absent)"
)


@needs_insertion
def test_a_late_fix_is_inserted_at_its_own_time_and_a_too_old_one_counted(
    estimator: RunningNode, client: Any
) -> None:
    beliefs, pub = BeliefStream(client, KEYS), position_publisher(client, KEYS, "ooo")
    msgs = walk(30)
    order = [m for m in msgs if m.seq != 25] + [msgs[25]]  # seq 25 arrives after 29 (a recovered fix)
    for m in order:
        put_position(pub, m)
    got = [beliefs.next() for _ in range(30)]
    in_order = make_smoother(SmootherConfig())
    for m in msgs:
        expect = feed(in_order, m)
    assert got[-1].current.t == expect.t
    assert np.allclose(got[-1].current.mean, expect.mean, atol=1e-9)
    assert np.allclose(got[-1].current.cov, expect.cov, atol=1e-9)
    put_position(
        pub, PositionMsg(t=msgs[2].t + 0.01, x=msgs[2].x, y=msgs[2].y, seq=30)
    )  # out of the window
    beliefs.assert_empty()
    c = estimator.node.counters
    assert c.rejected_by_reason() == {"too_old": 1} and c["late_filled"] == 1 and c["missed"] == 0
