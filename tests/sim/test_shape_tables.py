"""Tables and plots on the shape endpoints; reports from before the shape metrics say what they lack."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from sim import tables
from sim.report import table_document, write_plots


def _rec(seed: int, method: str, f: float, shape: bool = True) -> dict[str, Any]:
    rec: dict[str, Any] = {
        "setting": "s",
        "method": method,
        "seed": seed,
        "completeness": [10.0, 20.0, 30.0],
        "completeness_estimated": [5.0, 10.0, 15.0],
        "completeness_aligned": [6.0, 11.0, 16.0],
        "final_completeness": 30.0,
        "mean_completeness": 25.0,
        "final_completeness_estimated": 15.0,
        "mean_completeness_estimated": 12.5,
        "plan_ms": [10.0, 12.0],
    }
    if shape:
        for sfx in ("", "_estimated", "_aligned"):
            rec[f"fscore{sfx}"] = [f - 20.0, f - 10.0, f]
            rec[f"final_fscore{sfx}"] = f
            rec[f"mean_fscore{sfx}"] = f - 5.0
            rec[f"final_chamfer_m{sfx}"] = 0.02 if sfx != "_estimated" else None
    return rec


def _records(shape: bool = True) -> list[dict[str, Any]]:
    return [_rec(s, "mc40", 60.0 + 2 * s, shape) for s in range(3)] + [
        _rec(s, "tracking", 50.0 + s, shape) for s in range(3)
    ]


def test_paired_rows_compare_on_the_area_under_the_f_curve() -> None:
    row = tables.paired_rows(_records())[0]
    assert (row["a"], row["b"]) == ("mc40", "tracking")
    # mc40 - tracking per seed on AUC F: (55 + 2s) - (45 + s) = 10 + s -> mean 11, all three better.
    assert row["mean_f"].mean_diff == pytest.approx(11.0) and row["mean_f"].n_better == 3
    assert row["mean"].mean_diff == 0.0  # the completeness endpoints stay beside it
    text = table_document(_records())
    assert "AUC F@2cm" in text and "+11.0 [" in text
    assert "| 2.0 / – / 2.0 |" in text  # Chamfer in cm; an undefined one prints as a dash


def test_old_records_get_completeness_tables_and_one_line_on_what_they_lack() -> None:
    old = _records(shape=False)
    assert not tables.has_shape(old) and set(tables.summary_rows(old)[0]) >= set(tables.METRICS)
    assert "final_f" not in tables.summary_rows(old)[0] and "mean_f" not in tables.paired_rows(old)[0]
    text = table_document(old)
    assert "predate the shape metrics" in text and "F@2cm |" not in text
    mixed = _records()[:3] + old[3:]
    assert "3 of 6 runs predate the shape metrics" in tables.missing_shape_note(mixed)


def test_plots_are_written_for_both_curves(tmp_path: Path) -> None:
    files = write_plots(_records(), tmp_path)
    assert (tmp_path / "fscore.png").stat().st_size > 0 and (tmp_path / "completeness.svg").exists()
    (tmp_path / "old").mkdir()
    assert "plot_fscore" not in write_plots(_records(shape=False), tmp_path / "old")
    assert files["advantage"]


def test_merge_refuses_an_old_part_and_names_what_it_lacks(tmp_path: Path) -> None:
    from mua_bench import merge_results

    part = tmp_path / "old"
    part.mkdir()
    (part / "results.json").write_text(json.dumps({"schema_version": 4, "runs": _records(False)}))
    with pytest.raises(SystemExit, match="predates the shape metrics"):
        merge_results.merge("smoke", [part])
