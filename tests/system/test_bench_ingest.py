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
    # Every frame the stream sent was fused or dropped as stale by the time the row was written.
    assert (
        busy["frames_sent"] > 0 and busy["frames_fused"] + busy["frames_dropped_stale"] == busy["frames_sent"]
    )
    assert busy["p99_vs_idle"] > 0
