"""The aligned-frame table uses the sample std like every other table, and table.md re-renders."""

from __future__ import annotations

from sim.report import registration_markdown, table_document


def _rec(seed: int, aligned: float) -> dict:
    return {
        "setting": "s",
        "method": "mc40",
        "seed": seed,
        "final_completeness": 50.0,
        "mean_completeness": 40.0,
        "final_completeness_estimated": 45.0,
        "mean_completeness_estimated": 35.0,
        "final_completeness_aligned": aligned,
        "mean_completeness_aligned": aligned,
        "position_error_m": [0.1, 0.1],
        "heading_error_deg": [5.0, 5.0],
        "plan_ms": [10.0],
    }


def test_aligned_table_uses_the_sample_std() -> None:
    text = registration_markdown([_rec(0, 1.0), _rec(1, 3.0)])
    assert "2.0 ± 1.4 [" in text  # ddof = 1: sqrt(2); the population std would print 1.0
    assert "2.0 ± 1.0" not in text


def test_one_run_says_n_equals_one() -> None:
    assert "1.0 (n = 1)" in registration_markdown([_rec(0, 1.0)])


def test_table_document_has_title_tables_and_failures() -> None:
    failed = [{"run": 3, "setting": "s", "method": "mc40", "seed": 2, "error": "boom"}]
    doc = table_document([_rec(0, 1.0), _rec(1, 3.0)], failed, {"name": "demo", "description": "d"})
    assert doc.startswith("# demo\n\nd\n\n")
    assert "aligned (%)" in doc and "run 3 (s, mc40, seed 2): boom" in doc
