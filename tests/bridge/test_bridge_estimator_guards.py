"""The estimator service's guards as pure functions: seq bookkeeping, the noise floor and stamp checks,
the drop-oldest inbox, rate-limited logs (the chi-square gate and the restart rule: tests/estimator)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from bridge.errors import CodecError
from bridge.nodes.estimator_inbox import Inbox, Position
from bridge.nodes.estimator_outputs import check_stamps
from bridge.nodes.log_limit import RateLimitedLog
from estimator.sequence import SeqTracker, SeqVerdict
from estimator.track import floor_message


def test_seq_tracker_refuses_duplicates_counts_gaps_and_fills_them() -> None:
    s = SeqTracker()
    assert s.observe("a", 5) is SeqVerdict.NEW and s.missed == 0  # a late joiner opens no gap
    assert [s.observe("a", 5) for _ in range(5)] == [SeqVerdict.DUPLICATE] * 5
    assert s.observe("a", 9) is SeqVerdict.NEW and s.missed == 3  # 6, 7, 8 skipped
    assert s.observe("a", 7) is SeqVerdict.FILLED and s.missed == 2
    assert s.observe("a", 7) is SeqVerdict.DUPLICATE and s.missed == 2
    assert s.observe("b", 0) is SeqVerdict.NEW  # sources are independent
    assert s.observe("a", 1) is SeqVerdict.DUPLICATE  # before the first seen, not a gap
    # A key-identified source that starts its numbering again is not refused forever.
    k = SeqTracker(restart_gap=100)
    k.observe("key", 5000, anonymous=True)
    assert k.observe("key", 0, anonymous=True) is SeqVerdict.RESTARTED
    assert k.observe("key", 1, anonymous=True) is SeqVerdict.NEW


def test_seq_tracker_stays_bounded() -> None:
    s = SeqTracker(max_sources=3, max_holes=10)
    s.observe("a", 0)
    s.observe("a", 10**9)  # a huge gap: counted, only max_holes remembered
    assert s.missed == 10**9 - 1
    for src in "bcde":
        s.observe(src, 0)
    assert len(s) == 3


def test_noise_floor_and_stamps_are_refused_with_a_reason() -> None:
    assert floor_message(np.eye(2) * 1e-8, 1e-4) is None  # exactly the floor passes
    for R in (np.eye(2) * 1e-400, np.diag([0.01, 1e-12]), np.array([[1.0, 1.0], [1.0, 1.0]])):
        assert "below the floor of 0.0001 m" in str(floor_message(R, 1e-4))
    check_stamps(0.0, 2.0**31 - 1.0)
    for t in (3e9, 1e11, -3e9):
        with pytest.raises(CodecError) as exc:
            check_stamps(1.0, t)
        assert exc.value.reason == "out_of_range"


def _pos(i: int) -> Position:
    return Position(f"k/{i}", str(i).encode(), "application/json", None)


def test_inbox_displaces_the_oldest_fix_and_queries_go_first() -> None:
    box = Inbox(max_fixes=3, max_queries=1, max_displaced=2)
    for i in range(7):
        box.put_fix(_pos(i))
    assert box.put_query("q1") and not box.put_query("q2")
    got = [box.get(0.0) for _ in range(7)]
    assert got[0] == ("query", "q1")
    assert [k for k, _ in got[1:3]] == ["displaced", "displaced"]
    assert [it.payload for _, it in got[1:3]] == [b"0", b"1"]  # the oldest, for bookkeeping
    assert [(k, it.payload) for k, it in got[3:6]] == [("fix", b"4"), ("fix", b"5"), ("fix", b"6")]
    assert got[6] is None and box.take_undecoded() == 2  # 2 and 3: not even bookkept


def test_rate_limited_log_bounds_lines_per_reason(caplog: pytest.LogCaptureFixture) -> None:
    logger = logging.getLogger("test.rlog")
    rl = RateLimitedLog(logger, period_s=3600.0, burst=3)
    with caplog.at_level(logging.WARNING, logger="test.rlog"):
        logged = sum(rl.warning("bad", "bad input %d", i) for i in range(5000))
        logged += sum(rl.warning("other", "other input %d", i) for i in range(10))
        rl.flush()
    assert logged == 6
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 8 and "(4997 more bad rejections were not logged)" in lines
