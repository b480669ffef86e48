"""The estimator benches' bookkeeping (no processes): which belief answers a fix once beliefs are
coalesced, and the soak's flatness verdict."""

from __future__ import annotations

from typing import Any

import pytest

from mua_bench.estimator_load import cover_latencies
from mua_bench.soak import slope_per_min, verdict


def test_a_fix_is_answered_by_the_first_belief_at_or_past_it_received_after_its_put() -> None:
    sent = {"a": [(0.0, 10.0), (0.1, 10.1), (0.2, 10.2)], "b": [(0.0, 10.0)]}
    # a: one belief for the first fix, then one coalesced belief for the other two; b: none
    got = {"a": [(0.0, 10.004), (0.2, 10.25)], "b": []}
    lat = cover_latencies(sent, got)
    assert lat[:3] == pytest.approx([4.0, 150.0, 50.0]) and lat[3] is None
    # a belief at the fix's time but received before its put (a duplicate time) does not answer it
    assert cover_latencies({"a": [(0.1, 5.0)]}, {"a": [(0.1, 4.0), (0.1, 5.5)]}) == pytest.approx([500.0])


def _rows(n: int, est: Any, pln: Any, p99: Any) -> list[dict[str, Any]]:
    return [
        {"period": k, "estimator_rss_mb": est(k), "planner_rss_mb": pln(k), "p99_ms": p99(k)}
        for k in range(1, n + 1)
    ]


def test_the_soak_verdict_tells_flat_from_growing_and_a_plateau_from_a_leak() -> None:
    assert slope_per_min([1.0, 2.0, 3.0], [5.0, 7.0, 9.0]) == pytest.approx(2.0)
    assert slope_per_min([1.0], [5.0]) == 0.0
    flat = verdict(_rows(30, lambda k: 100.0 + 0.1 * (k % 2), lambda k: 200.0, lambda k: 20.0), 60.0)
    assert flat["verdict"] == "flat" and abs(flat["estimator_rss_slope_mb_per_min"]) < 0.01
    leak = verdict(_rows(30, lambda k: 100.0 + 1.0 * k, lambda k: 200.0, lambda k: 20.0 + k), 60.0)
    assert leak["verdict"] == "not flat: estimator_rss, p99"
    assert leak["estimator_rss_slope_mb_per_min"] == pytest.approx(1.0)
    assert leak["second_half_slope_per_min"]["estimator_rss_mb"] == pytest.approx(1.0)
    plateau = verdict(_rows(30, lambda k: 100.0, lambda k: 200.0 + min(k, 10), lambda k: 20.0), 60.0)
    assert plateau["verdict"] == "not flat: planner_rss"
    assert plateau["second_half_slope_per_min"]["planner_rss_mb"] == pytest.approx(0.0, abs=1e-9)


def test_the_soak_progress_file_joins_periods_as_they_come_and_a_restart_resets_cpu(tmp_path: Any) -> None:
    import json

    from mua_bench.soak import _Progress

    prog = _Progress(tmp_path, quick=False, period=60.0)
    line = {"period": 1, "sent": 10, "answered": 9, "plan_errors": 0, "totals": {"fixes_published": 10}}
    # (estimator pid, CPU s, RSS MB, planner pid, CPU s, RSS MB) per sampled period
    samples: list[Any] = [(1, 6.0, 100.0, 2, 12.0, 200.0)]
    prog.write({"event": "kill -9 and restart", "minute": 0.5})
    prog.catch_up([line], samples, [1.0])
    prog.catch_up([line], samples, [1.0])  # nothing new: nothing written twice
    assert len(prog.rows) == 1 and prog.rows[0]["lost"] == 1 and prog.rows[0]["estimator_cpu_pct"] == 10.0
    samples.append((3, 3.0, 90.0, 2, 18.0, 201.0))  # the estimator restarted (new pid), the planner not
    prog.catch_up([line, {**line, "period": 2}], samples, [1.0, 2.0])
    row = prog.rows[1]
    assert row["estimator_cpu_pct"] == 5.0 and row["planner_cpu_pct"] == 10.0 and row["stage"] == "minute 2"
    prog.close()
    docs = [json.loads(ln) for ln in (tmp_path / "progress.jsonl").read_text().splitlines()]
    assert [d.get("stage", d.get("event")) for d in docs] == ["kill -9 and restart", "minute 1", "minute 2"]
    assert docs[1]["totals"] == {"fixes_published": 10}
