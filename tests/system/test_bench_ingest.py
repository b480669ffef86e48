"""Smoke run of the planner-ingest benchmark (numbers live in the benchmark, never asserted here)."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.system, pytest.mark.timeout(300)]


def test_bench_ingest_quick_returns_the_three_rows_with_frame_counts() -> None:
    from mua_bench.ingest import run

    result = run(quick=True)
    rows = {r["stage"]: r for r in result["rows"]}
    assert set(rows) == {
        "plan(mc) idle, same map",
        "plan(mc) idle, new frame before each",
        "plan(mc) ingesting 30fps 640x480",
    }
    busy = rows["plan(mc) ingesting 30fps 640x480"]
    assert all(r["n"] == 5 for r in rows.values())
    # Every frame the planner received was fused, dropped as stale or otherwise counted (a loaded machine
    # can leave a frame without a belief in time) by the time the row was written: none lost silently.
    # (A put the transport drops under congestion never arrives: received <= sent.)
    accounted = busy["frames_fused"] + busy["frames_dropped_stale"] + busy["frames_left_otherwise"]
    assert 0 < busy["frames_received"] <= busy["frames_sent"], busy
    assert accounted == busy["frames_received"], busy
    assert busy["p99_vs_idle"] > 0
