"""Scale-out by target: two estimator processes of one share group (``--share``), 20 targets from real
advanced publishers, one estimator killed (SIGKILL) half-way.

Before the kill each target is fused by exactly one of them (their tracked targets are disjoint and
cover the 20; each counts the others' fixes ``not_owned``). After it, the survivor takes the dead one's
targets over, replays their sources' caches, and ends with every target's every fix fused once: 80 of
80 accepted per target, nothing refused, and each final belief equal to a direct smoother over the
target's fixes (1e-9). Every target's belief stream reaches its last fix."""

from __future__ import annotations

import json
import os
import queue
import signal
import time
from typing import Any

import numpy as np
import pytest

from bridge.clients.position_source import PositionSource
from bridge.wire import codecs
from bridge.wire.beliefs import decode_belief
from estimator import SmootherConfig, make_smoother

N_TARGETS, RATE_HZ, N_FIXES = 20, 20.0, 80
SHARE = ("--share", "g", "--status-period", "0.5", "--peer-wait", "0")


def _fix(j: int, k: int) -> codecs.PositionMsg:
    t = k / RATE_HZ
    return codecs.PositionMsg(t=t, x=0.3 * t + 0.01 * ((7 * k + j) % 5), y=float(j) - 0.01 * (k % 3), seq=k)


def _publish(sources: list[PositionSource], ks: range) -> None:
    t0 = time.monotonic()
    for i, k in enumerate(ks):
        if (wait := t0 + i / RATE_HZ - time.monotonic()) > 0:
            time.sleep(wait)
        for j, src in enumerate(sources):
            src.put(codecs.encode_position(_fix(j, k)))


def _direct(j: int) -> Any:
    s = make_smoother(SmootherConfig())
    for k in range(N_FIXES):
        m = _fix(j, k)
        b = s.update(m.t, np.array([m.x, m.y]))
    return b


@pytest.mark.system
def test_two_estimators_share_the_targets_and_the_survivor_takes_over_a_killed_ones(
    services: Any, probe_factory: Any
) -> None:
    e0 = services.start_service("e0", "estimator", "--node-id", "e0", *SHARE)
    e1 = services.start_service(
        "e1", "estimator", "--node-id", "e1", "--connect", e0.endpoints[0], *SHARE
    )
    probe = probe_factory([e0.endpoints[0], e1.endpoints[0]])
    both = ["e0", "e1"]
    for node_id in both:  # each sees the other before a fix is sent
        probe.status("estimator", node_id, 20.0, lambda s: (s.get("share") or {}).get("members") == both)
    beliefs: queue.Queue[tuple[float, bytes]] = queue.Queue()
    sub = probe.session.declare_subscriber(
        probe.keys.belief("*"), lambda s: beliefs.put((time.monotonic(), s.payload.to_bytes()))
    )
    ids = [f"tg{j:02d}" for j in range(N_TARGETS)]
    sources = [
        PositionSource(
            probe.session, probe.keys.position(i), encoding=codecs.POSITION_JSON_ENCODING,
            cache_max_samples=1000,
        )
        for i in ids
    ]
    assert all(s.wait_matched(20.0) for s in sources)
    half = N_FIXES // 2
    _publish(sources, range(half))
    done_half = lambda s: sum(c.get("accepted", 0) for c in s["per_target"].values()) > 0  # noqa: E731
    st = {n: probe.status("estimator", n, 20.0, done_half) for n in both}
    owned = {n: set(st[n]["targets"]) for n in both}
    assert owned["e0"].isdisjoint(owned["e1"]) and owned["e0"] | owned["e1"] == set(ids), owned
    assert owned["e0"] and owned["e1"], owned  # 20 targets: each member wins some
    os.kill(e1.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    _publish(sources, range(half, N_FIXES))

    def all_fused(s: dict[str, Any]) -> bool:
        per = s["per_target"]
        return all(per.get(i, {}).get("accepted", 0) >= N_FIXES for i in ids)

    final = probe.status("estimator", "e0", 60.0, all_fused)
    c = final["counters"]
    assert c["targets_taken_over"] == len(owned["e1"]) and c.get("rejected", 0) == 0, c
    assert c["not_owned"] >= half * len(owned["e1"]), c  # e1's fixes reached e0 and were not fused there
    assert c.get("dropped_oldest", 0) == 0 and c.get("missed", 0) == 0, c
    for i in ids:
        per = final["per_target"][i]
        assert per["accepted"] == N_FIXES and per["received"] == N_FIXES, (i, per)  # each fix once
    sub.undeclare()
    last: dict[str, Any] = {}
    first_after: dict[str, float] = {}
    while not beliefs.empty():
        t_rx, payload = beliefs.get()
        b = decode_belief(payload)
        last[b.target_id] = b
        if t_rx > t_kill and b.target_id in owned["e1"]:
            first_after.setdefault(b.target_id, t_rx - t_kill)
    for j, i in enumerate(ids):
        got, want = last[i].current, _direct(j)
        assert got.t == want.t == (N_FIXES - 1) / RATE_HZ, i
        np.testing.assert_allclose(got.mean, want.mean, rtol=0, atol=1e-9)
        np.testing.assert_allclose(got.cov, want.cov, rtol=0, atol=1e-9)
    assert set(first_after) == owned["e1"]
    print(json.dumps({"handover_s": sorted(round(v, 3) for v in first_after.values())}))
    for s in sources:
        s.close()
