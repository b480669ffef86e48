"""A coalesced backlog (``coalesce_max`` > 1) against one belief per fix, over real Zenoh sessions and real
GTSAM: the same fixes queued while the loop is held give the same counters and the same final belief
(bit for bit with one smoother update per fix, ``batch_max = 1``; to 1e-9 with the batch's fixes fused
in one update each ``batch_max``, the default; both equal to a direct smoother to 1e-9), fewer beliefs,
none older than one published, the last naming the last accepted fix; an output failure at the end of a
batch publishes nothing for that fix and rebuilds the track without it."""

from __future__ import annotations

import itertools
import tempfile
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from bridge_helpers import BeliefStream
from bridge_nodes import start_node
from bridge_strategies import same_bits

from bridge.clients.position_source import PositionSource
from bridge.net.session import ZenohSettings, open_session
from bridge.nodes.estimator_inbox import Inbox, Position
from bridge.wire import codecs
from bridge.wire.codecs import BeliefMsg, PositionMsg
from bridge.wire.keys import Keys
from estimator import SmootherConfig, make_smoother

KEYS = Keys()


def _pos(key: str, i: int, kind: str = "position") -> Position:
    return Position(key, str(i).encode(), "application/json", None, kind)


def test_take_more_takes_one_keys_fixes_in_order_up_to_a_pose_or_the_limit() -> None:
    box = Inbox(max_fixes=100, max_queries=1)
    for i, key in enumerate("abab" + "a" + "b"):
        box.put_fix(_pos(key, i))
    box.put_fix(_pos("a", 6, "pose"))
    box.put_fix(_pos("a", 7))
    assert [it.payload for it in box.take_more("a", 2)] == [b"0", b"2"]  # the limit
    assert [it.payload for it in box.take_more("a", 10)] == [b"4"]  # stops at a's pose
    assert [it.payload for it in box.take_more("c", 10)] == [] and box.take_more("b", 0) == []
    rest = [box.get(0.0) for _ in range(5)]
    assert [(k, it.key, it.payload) for k, it in rest] == [  # type: ignore[misc]
        ("fix", "b", b"1"),
        ("fix", "b", b"3"),
        ("fix", "b", b"5"),
        ("fix", "a", b"6"),
        ("fix", "a", b"7"),
    ]


def _stream(n: int, seed: int, y0: float) -> list[PositionMsg]:
    """A walk with bounded noise plus the inputs that are refused or handled apart: an outlier, a
    duplicate seq, a sigma below the floor and a late fix (inside the window)."""
    rng = np.random.default_rng(seed)
    noise = np.clip(rng.normal(0.0, 0.1, (n, 2)), -0.2, 0.2)
    msgs = [PositionMsg(t=0.1 * k, x=0.05 * k + noise[k, 0], y=y0 + noise[k, 1], seq=k) for k in range(n)]
    late = msgs.pop(45)  # arrives after 49: inserted at its own time
    msgs.insert(49, late)
    msgs.insert(20, PositionMsg(t=msgs[19].t + 0.05, x=50.0, y=y0))  # outlier
    msgs.insert(30, msgs[28])  # duplicate seq
    msgs.insert(70, PositionMsg(t=msgs[69].t + 0.05, x=msgs[69].x, y=y0, sigma=1e-9))
    return msgs


def _held_run(endpoint: str, streams: dict[str, list[PositionMsg]], **kw: Any) -> dict[str, Any]:
    """Queue every fix while the loop is held, release it, collect every belief until the last fix's."""
    running = start_node(endpoint, **kw)
    node, release = running.node, threading.Event()
    original = node._inbox.get

    def held_get(timeout_s: float) -> Any:
        release.wait(30.0)
        return original(timeout_s)

    node._inbox.get = held_get  # type: ignore[method-assign]
    time.sleep(0.2)  # the get in flight (<= 50 ms) returns before the first fix is sent
    try:
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            beliefs = BeliefStream(session, KEYS)
            sources = {
                tid: PositionSource(session, KEYS.position(tid), encoding=codecs.POSITION_JSON_ENCODING)
                for tid in streams
            }
            assert all(s.wait_matched(5.0) for s in sources.values())
            total = sum(len(m) for m in streams.values())
            longest = max(len(m) for m in streams.values())
            for k in range(longest):  # interleaved, as sources at one rate would arrive
                for tid, msgs in streams.items():
                    if k < len(msgs):
                        sources[tid].put(codecs.encode_position(msgs[k]))
            deadline = time.monotonic() + 10.0
            while len(node._inbox) < total and time.monotonic() < deadline:
                time.sleep(0.01)
            assert len(node._inbox) == total
            release.set()
            final_t = {tid: max(m.t for m in msgs) for tid, msgs in streams.items()}
            got: dict[str, list[BeliefMsg]] = {tid: [] for tid in streams}
            while any(not got[t] or got[t][-1].current.t < final_t[t] for t in streams):
                b = beliefs.next(timeout=20)
                got[b.target_id].append(b)
            last_seq = {tid: msgs[-1].seq for tid, msgs in streams.items()}
            while any(got[t][-1].measurement != ("position", final_t[t], last_seq[t]) for t in streams):
                b = beliefs.next(timeout=20)  # the last fix arrived late: its belief follows
                got[b.target_id].append(b)
            beliefs.assert_empty()
            for s in sources.values():
                s.close()
        return {"beliefs": got, "counters": node.counters.as_dict(), "per_target": node.per_target}
    finally:
        release.set()
        running.stop()


def _endpoints(n: int) -> Iterator[list[str]]:
    with tempfile.TemporaryDirectory(prefix="muaz") as d:
        yield [f"unixsock-stream/{d}/zenoh{i}.sock" for i in range(n)]


@pytest.fixture
def more_endpoints() -> Iterator[list[str]]:
    yield from _endpoints(2)


def test_a_coalesced_backlog_equals_one_belief_per_fix(endpoint: str, more_endpoints: list[str]) -> None:
    streams = {"a": _stream(150, 1, 0.0), "b": _stream(150, 2, 3.0)}
    one = _held_run(endpoint, streams, coalesce_max=1)
    many = _held_run(more_endpoints[0], streams, coalesce_max=64, batch_max=1)
    fused = _held_run(more_endpoints[1], streams, coalesce_max=64)  # one update per batch of fixes
    c1, c64, cb = one["counters"], many["counters"], fused["counters"]
    assert c64.pop("coalesced") > 200 and cb.pop("coalesced") > 200 and "coalesced" not in c1
    # the cache-recovery counters count how samples arrived (live or fetched), which timing decides
    c1, c64, cb = ({k: v for k, v in c.items() if not k.startswith("cache_")} for c in (c1, c64, cb))
    assert c1 == c64 == cb  # received, accepted, every rejection reason, late_filled, missed: the same
    assert c1["rejected.outlier"] == 2 and c1["rejected.duplicate"] == 2 and c1["rejected.sigma_floor"] == 2
    for tid, msgs in streams.items():
        b1, b64, bb = one["beliefs"][tid], many["beliefs"][tid], fused["beliefs"][tid]
        assert len(b1) == one["per_target"].get(tid)["accepted"] == 150 and len(b64) < 10 and len(bb) < 10
        for got in (b1, b64, bb):
            assert all(x.current.t <= y.current.t for x, y in itertools.pairwise(got))
        last1, last64, lastb = b1[-1], b64[-1], bb[-1]
        assert last64.seq == last1.seq == lastb.seq == 150
        assert last64.measurement == last1.measurement == lastb.measurement
        for field in ("t", "mean", "cov"):
            assert same_bits(getattr(last1.current, field), getattr(last64.current, field))
            assert same_bits(getattr(last1.predicted, field), getattr(last64.predicted, field))
            for part in ("current", "predicted"):
                want = np.asarray(getattr(getattr(last1, part), field))
                assert np.allclose(getattr(getattr(lastb, part), field), want, rtol=0, atol=1e-9)
        direct = make_smoother(SmootherConfig())  # the fixes the service accepted, in arrival order
        seen: set[int | None] = {None}  # the outlier and the sigma-floor fix carry no seq
        for m in msgs:
            if m.seq not in seen:
                seen.add(m.seq)
                expect = direct.update(m.t, np.array([m.x, m.y]))
        assert last64.current.t == expect.t
        assert np.allclose(last64.current.mean, expect.mean, rtol=0, atol=1e-9)
        assert np.allclose(last64.current.cov, expect.cov, rtol=0, atol=1e-9)


def test_an_output_failure_at_the_end_of_a_batch_publishes_nothing_for_that_fix(
    endpoint: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import bridge.nodes.estimator_outputs as fixes_mod

    real = codecs.encode_odometry_cdr
    t_fail = round(0.1 * 19, 10)

    def flaky(b: Any, frame_id: str = "world") -> bytes:
        if b.t == t_fail:
            raise RuntimeError("injected encoding failure")
        return real(b, frame_id=frame_id)

    monkeypatch.setattr(fixes_mod.codecs, "encode_odometry_cdr", flaky)
    msgs = [PositionMsg(t=round(0.1 * k, 10), x=0.05 * k, y=0.01 * (k % 3), seq=k) for k in range(20)]
    out = _partial_run(endpoint, msgs)
    got, c = out["beliefs"], out["counters"]
    # the first fix starts the track (its own belief); 18 more are fused; the 20th fails to encode
    assert [b.seq for b in got] == [1, 20] and got[-1].current.t == 2.0
    assert c["internal_error"] == 1 and c["track_rebuilt"] == 1 and c["accepted"] == 20
    direct = make_smoother(SmootherConfig())
    for m in [*msgs[:19], PositionMsg(t=2.0, x=1.0, y=0.0, seq=20)]:
        expect = direct.update(m.t, np.array([m.x, m.y]))
    assert np.allclose(got[-1].current.mean, expect.mean, rtol=0, atol=1e-9)


def _partial_run(endpoint: str, msgs: list[PositionMsg]) -> dict[str, Any]:
    """``msgs`` queued while the loop is held (one batch), then one more fix at t = 2 once it is free."""
    running = start_node(endpoint, coalesce_max=64)
    node, release = running.node, threading.Event()
    original = node._inbox.get

    def held_get(timeout_s: float) -> Any:
        release.wait(30.0)
        return original(timeout_s)

    node._inbox.get = held_get  # type: ignore[method-assign]
    time.sleep(0.2)
    try:
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            beliefs = BeliefStream(session, KEYS)
            src = PositionSource(session, KEYS.position("f"), encoding=codecs.POSITION_JSON_ENCODING)
            assert src.wait_matched(5.0)
            for m in msgs:
                src.put(codecs.encode_position(m))
            deadline = time.monotonic() + 10.0
            while len(node._inbox) < len(msgs) and time.monotonic() < deadline:
                time.sleep(0.01)
            release.set()
            first = beliefs.next(timeout=20)
            beliefs.assert_empty(0.5)  # the batch's belief failed: nothing else
            src.put(codecs.encode_position(PositionMsg(t=2.0, x=1.0, y=0.0, seq=20)))
            got = [first, beliefs.next(timeout=20)]
            src.close()
        return {"beliefs": got, "counters": node.counters.as_dict()}
    finally:
        release.set()
        running.stop()
