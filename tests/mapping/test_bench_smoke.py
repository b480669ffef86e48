"""The mapping benchmark runs in quick mode and returns the agreed result shape."""

from __future__ import annotations

import math

from mapping import bench


def test_quick_bench_returns_rows_for_fusion_and_frontier() -> None:
    result = bench.run(quick=True)
    assert result["name"] == "mapping"
    stages = [row["stage"] for row in result["rows"]]
    assert any(s.startswith("integrate") for s in stages)
    assert any(s.startswith("frontier") for s in stages)
    for row in result["rows"]:
        assert row["n"] == 5
        assert math.isfinite(row["p50_ms"]) and 0.0 < row["p50_ms"] <= row["p99_ms"]
    assert all(isinstance(note, str) for note in result["notes"])
    assert "occupied" in result["notes"][-1]
