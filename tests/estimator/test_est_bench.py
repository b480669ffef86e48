"""Smoke test of the estimator benchmark module (no timing is asserted)."""

from __future__ import annotations

from estimator import BACKENDS
from estimator.bench import run


def test_bench_quick_returns_rows_for_every_backend() -> None:
    result = run(quick=True)
    assert result["name"] == "estimator" and result["notes"]
    stages = {row["stage"] for row in result["rows"]}
    for backend in BACKENDS:
        assert f"{backend}: update + 4x4 cov" in stages and f"{backend}: predict" in stages
    for row in result["rows"]:
        assert row["n"] == 50 and 0.0 < row["p50_ms"] <= row["p99_ms"]
