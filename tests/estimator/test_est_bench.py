"""Smoke test of the estimator benchmark module (no timing is asserted)."""

from __future__ import annotations

from estimator import BACKENDS
from mua_bench.estimator import run


def test_bench_quick_returns_rows_for_every_backend() -> None:
    result = run(quick=True)
    assert result["name"] == "estimator" and result["notes"]
    stages = {row["stage"] for row in result["rows"]}
    for backend in BACKENDS:
        assert f"{backend}: update + 4x4 cov" in stages and f"{backend}: predict" in stages
        assert f"{backend}: update_pose + 9x9 cov" in stages
        assert f"{backend}: late update_pose (re-applies the window)" in stages
        assert f"{backend}: update_pose + 9x9 cov, no lateral factor" in stages
        assert f"{backend}: late update_pose, no lateral factor" in stages
    for row in result["rows"]:
        # pose rows alternate in-order and late poses: half the steps each
        assert row["n"] == (25 if "update_pose" in row["stage"] else 50)
        assert 0.0 < row["p50_ms"] <= row["p99_ms"]
