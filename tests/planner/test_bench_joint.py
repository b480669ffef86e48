"""The joint benchmark runs in quick mode and returns its rows (timings per robot count, the greedy
and the assignments against brute force)."""

from __future__ import annotations

import math

from mua_bench import joint as bench_joint


def test_quick_joint_bench() -> None:
    result = bench_joint.run(quick=True)
    assert result["name"] == "joint"
    stages = [row["stage"] for row in result["rows"]]
    assert stages[:5] == ["single_warm", "joint_R1", "joint_R2", "joint_R3", "joint_R4"]
    for row in result["rows"][1:5]:
        assert math.isfinite(row["over_R_single"]) and row["over_R_single"] > 0
    for row in result["rows"]:
        if row["stage"].startswith("greedy_vs_brute"):
            assert 0.0 <= row["exact_fraction"] <= row["within_5pct_fraction"] <= 1.0
        if row["stage"].startswith("assignment"):
            assert row["hung_add_exact_fraction"] == 1.0  # exact whenever values add up
