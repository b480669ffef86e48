"""The registration benchmark runs in quick mode, registers its frames and returns the result shape."""

from __future__ import annotations

import math

from mua_bench import registration as bench_registration


def test_quick_registration_bench() -> None:
    result = bench_registration.run(quick=True)
    assert result["name"] == "registration"
    assert result["rows"][0]["stage"].startswith("register 320x240")
    for row in result["rows"]:
        assert row["n"] == 5
        assert math.isfinite(row["p50_ms"]) and 0.0 < row["p50_ms"] <= row["p99_ms"]
    assert "accepted 8/8" in result["notes"][0]
