"""The loop benchmark's quick mode returns the bench contract with every loop stage (no timing asserted)."""

from __future__ import annotations

from mua_bench import loop as bench_loop


def test_bench_loop_quick_reports_every_stage() -> None:
    result = bench_loop.run(quick=True)
    assert result["name"] == "loop" and result["notes"]
    stages = {row["stage"]: row for row in result["rows"]}
    assert {"iteration", "plan", "estimate", "render", "fuse", "metric"} <= set(stages)
    for row in result["rows"]:
        assert row["n"] == 2 and 0.0 <= row["p50_ms"] <= row["p99_ms"]
