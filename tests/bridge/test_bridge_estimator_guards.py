"""The estimator service's guards as pure functions: seq bookkeeping, the chi-square gate, the noise
floor and stamp checks, consistency of refused fixes, the drop-oldest inbox, rate-limited logs."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from bridge.errors import CodecError
from bridge.nodes.estimator_checks import (
    Fix,
    check_noise_floor,
    check_stamps,
    chi2_threshold,
    consistent,
    innovation,
)
from bridge.nodes.estimator_inbox import Inbox, Position
from bridge.nodes.log_limit import RateLimitedLog
from bridge.nodes.seq_tracker import SeqTracker, SeqVerdict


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


def test_chi2_threshold_is_the_2_dof_quantile() -> None:
    # P(chi2_2 <= x) = 1 - exp(-x / 2)
    for p in (0.5, 0.95, 0.9999):
        assert math.isclose(1.0 - math.exp(-chi2_threshold(p) / 2.0), p, rel_tol=1e-12)
    with pytest.raises(ValueError):
        chi2_threshold(1.0)


def _fix(t: float, x: float, y: float = 0.0, s: float = 0.1) -> Fix:
    return Fix(t=t, z=np.array([x, y]), R=np.eye(2) * s * s)


def test_innovation_matches_a_hand_computed_kalman_step() -> None:
    mean = np.array([1.0, 2.0, 0.5, 0.0])
    cov = np.diag([0.04, 0.04, 0.01, 0.01])
    inn = innovation(mean, cov, 10.0, 0.01, _fix(11.0, 1.8, 2.0))
    # predicted position (1.5, 2), its variance 0.04 + 0.01 + 0.01/3 + 0.01 (R), offset 0.3
    s2 = 0.04 + 0.01 + 0.01 / 3.0 + 0.01
    assert math.isclose(inn.d2, 0.3**2 / s2, rel_tol=1e-12) and inn.posterior_ok
    far = innovation(mean, cov, 10.0, 0.01, _fix(11.0, 1e9, 2.0))
    assert far.d2 > chi2_threshold(0.9999)
    late = innovation(mean, cov, 10.0, 0.01, _fix(9.0, 0.5, 2.0))  # backward: still on the track
    assert late.d2 < 1.0


def test_noise_floor_and_stamps_are_refused_with_a_reason() -> None:
    check_noise_floor(np.eye(2) * 1e-8, 1e-4)  # exactly the floor passes
    for R in (np.eye(2) * 1e-400, np.diag([0.01, 1e-12]), np.array([[1.0, 1.0], [1.0, 1.0]])):
        with pytest.raises(CodecError) as exc:
            check_noise_floor(R, 1e-4)
        assert exc.value.reason == "sigma_floor"
    check_stamps(0.0, 2.0**31 - 1.0)
    for t in (3e9, 1e11, -3e9):
        with pytest.raises(CodecError) as exc:
            check_stamps(1.0, t)
        assert exc.value.reason == "out_of_range"


def test_consistent_refused_fixes_agree_with_each_other() -> None:
    kw = dict(q_c=0.01, init_pos_var=1.0, init_vel_var=1.0, threshold=chi2_threshold(0.9999), max_gap_s=60.0)
    track = [_fix(3600.0 + k, 0.5 * k) for k in range(3)]
    assert consistent(track, **kw)
    assert not consistent([track[0], _fix(3601.0, 500.0), track[2]], **kw)  # one is far off
    assert not consistent([track[0], _fix(3500.0, 0.5)], **kw)  # time goes back
    assert not consistent([track[0], _fix(3700.0, 0.5)], **kw)  # a jump between them too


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


def test_innovation_written_in_floats_equals_the_matrix_form() -> None:
    from bridge.nodes.estimator_checks import _propagate

    rng = np.random.default_rng(5)
    for _ in range(500):
        A = rng.normal(size=(4, 4))
        C, m = A @ A.T + 0.01 * np.eye(4), rng.normal(size=4)
        dt, q = float(rng.uniform(-3, 3)), float(rng.uniform(0.001, 0.1))
        f = Fix(t=10.0 + dt, z=rng.normal(size=2), R=np.diag(rng.uniform(0.01, 1.0, 2)))
        mp, P = _propagate(m, C, dt, q)
        nu = f.z - mp[:2]
        d2 = float(nu @ np.linalg.solve(P[:2, :2] + f.R, nu))
        got = innovation(m, C, 10.0, q, f)
        assert math.isclose(got.d2, d2, rel_tol=1e-10, abs_tol=1e-12) and got.posterior_ok
