"""The mapping benchmark runs in quick mode and returns the agreed result shape."""

from __future__ import annotations

import math

from mua_bench import mapping as bench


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
    fusion = {row["stage"]: row for row in result["rows"] if row["stage"].startswith("integrate")}
    assert set(fusion) == {"integrate 320x240", "integrate 640x480", "integrate 1280x720"}
    assert [fusion[s]["pool"] for s in sorted(fusion, key=lambda s: int(s.split()[1].split("x")[0]))] == [
        1,
        2,
        4,
    ]
    for row in fusion.values():
        assert 0.0 <= row["labels_differ_pct"] <= 0.5 and row["exact_p50_ms"] > 0.0
        for other in ("open3d_tsdf_p50_ms", "octomap_p50_ms"):  # timed, or skipped with a note
            assert row.get(other, 1.0) > 0.0
            assert other in row or any(other.split("_p50")[0] in note for note in result["notes"])
    assert fusion["integrate 320x240"]["labels_differ_pct"] == 0.0  # the exact rule at this size
    assert "occupied" in result["notes"][-1]
