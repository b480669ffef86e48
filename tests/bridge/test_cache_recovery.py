"""Cache recovery with real zenoh sessions: a source found late (its live samples first) is fetched
from its advanced publisher's cache by sequence number and handed over in order, each sample once,
whether its token or its first live sample makes it known; a repeated sample is dropped and counted."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from bridge.clients.position_source import PositionSource
from bridge.net.session import ZenohSettings, open_session
from bridge.nodes.cache_recovery import CacheRecovery, cache_key_of_token
from bridge.nodes.counters import Counters

KEY = "t/v1/target/d/position"


class Sink:
    def __init__(self) -> None:
        self.got: list[int] = []
        self.lock = threading.Lock()

    def __call__(self, sample: Any) -> None:
        with self.lock:
            self.got.append(int(sample.payload.to_bytes()))

    def wait(self, n: int, timeout_s: float = 10.0) -> list[int]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                if len(self.got) >= n:
                    return list(self.got)
            time.sleep(0.02)
        with self.lock:
            return list(self.got)


@pytest.fixture
def pair(endpoint: str) -> Iterator[tuple[Any, Any]]:
    with (
        open_session(ZenohSettings(listen=(endpoint,))) as a,
        open_session(ZenohSettings(connect=(endpoint,))) as b,
    ):
        yield a, b


def test_token_keys_name_the_source_and_its_cache() -> None:
    key = f"{KEY}/@adv/pub/ab12/7/_"
    assert cache_key_of_token(key) == ("ab12/7", key)
    assert cache_key_of_token(KEY) is None and cache_key_of_token("x/@adv/pub/ab12") is None


def test_a_source_found_late_is_fetched_from_its_cache_in_order_once(pair: tuple[Any, Any]) -> None:
    a, b = pair
    src = PositionSource(a, KEY, encoding="text/plain", cache_max_samples=1000)
    for k in range(300):
        src.put(str(k).encode())  # before anyone listens: only the cache has them
    counters, sink = Counters("t", "0"), Sink()
    rec = CacheRecovery(b, "t/v1/target/*/position", sink, counters)
    sub = b.declare_subscriber("t/v1/target/*/position", rec.on_sample)  # a plain subscriber: no history
    try:
        time.sleep(0.3)
        rec.start()
        for k in range(300, 400):
            src.put(str(k).encode())
        got = sink.wait(400)
        assert got == list(range(400)), (got[:5], len(got))
        assert counters["cache_queries"] >= 1 and counters["cache_recovered"] >= 300
        sub.undeclare()
        # The same samples again, as the subscriber's own history or heartbeat recovery repeats them.
        again = b.get(
            f"{KEY}/@adv/pub/**",
            consolidation=zenoh.ConsolidationMode.NONE,
            accept_replies=zenoh.ReplyKeyExpr.ANY,
        )
        for reply in again:
            if reply.ok is not None:
                rec.on_sample(reply.ok)
        assert sink.wait(401, timeout_s=0.5) == list(range(400))
        assert counters["cache_duplicate"] >= 400
    finally:
        rec.close()
        src.close()


def test_the_first_live_sample_starts_recovery_even_before_the_token(pair: tuple[Any, Any]) -> None:
    a, b = pair
    src = PositionSource(a, KEY, encoding="text/plain", cache_max_samples=1000)
    for k in range(50):
        src.put(str(k).encode())
    counters, sink = Counters("t", "0"), Sink()
    rec = CacheRecovery(b, "t/v1/target/*/position", sink, counters)  # never started: no token watch
    sub = b.declare_subscriber("t/v1/target/*/position", rec.on_sample)
    try:
        time.sleep(0.3)
        rec._worker.start()  # the worker only: recovery must come from the first sample
        for k in range(50, 60):
            src.put(str(k).encode())
        assert sink.wait(60) == list(range(60))
    finally:
        sub.undeclare()
        rec.close()
        src.close()
