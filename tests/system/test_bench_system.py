"""Smoke run of the system benchmark (numbers live in the benchmark, never asserted here)."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.system, pytest.mark.timeout(120)]


def test_bench_system_quick_returns_rows_for_every_stage() -> None:
    from mua_bench.bridge_system import STAGES, run

    result = run(quick=True)
    assert result["name"] == "bridge-system"
    stages = [r["stage"] for r in result["rows"]]
    assert [s for s in stages if s.endswith("loopback")] == [f"{s} loopback" for s in STAGES]
    for row in result["rows"]:
        assert row["n"] == 3 and 0 < row["p50_ms"] <= row["p99_ms"] <= row["max_ms"]
    assert all(isinstance(n, str) for n in result["notes"])
