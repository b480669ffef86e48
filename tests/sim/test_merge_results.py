"""mua_bench.merge_results: an experiment run in parts merges into what one run gives."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mua_bench import merge_results
from sim.experiments import base_config, plan_runs, run_experiment
from sim.presets import PRESETS
from sim.report import strip_timing, write_report


def _report(tmp: Path, name: str, methods: list[str] | None) -> Path:
    exp = PRESETS["smoke"]
    base = base_config(exp, {"sim": {"cache_dir": str(tmp / "cache")}, "episode": {"iterations": 1}})
    runs = plan_runs(exp, base, seeds=2, methods=methods)
    write_report(tmp / name, run_experiment(runs, workers=1, progress=False), base, experiment=exp.describe())
    return tmp / name


def _comparable(doc: dict[str, Any]) -> Any:
    return strip_timing(
        [{k: v for k, v in r.items() if k not in ("plan_ms", "registration_ms")} for r in doc["runs"]]
    )


def test_parts_merge_into_the_whole_grid(tmp_path: Path) -> None:
    whole = _report(tmp_path, "whole", None)
    a = _report(tmp_path, "a", ["tracking"])  # the second method first: the merge restores the order
    b = _report(tmp_path, "b", ["mc10"])
    assert merge_results.main(["--preset", "smoke", str(tmp_path / "merged"), str(a), str(b)]) == 0
    merged = json.loads((tmp_path / "merged" / "results.json").read_text())
    ref = json.loads((whole / "results.json").read_text())
    assert [(r["run"], r["method"], r["seed"]) for r in merged["runs"]] == [
        (r["run"], r["method"], r["seed"]) for r in ref["runs"]
    ]
    assert _comparable(merged) == _comparable(ref)
    assert merged["paired"] == ref["paired"]  # completeness differences only: no timing in them
    assert (tmp_path / "merged" / "table.md").read_text().startswith("# smoke")


def test_overlapping_parts_are_refused(tmp_path: Path) -> None:
    a = _report(tmp_path, "a", ["tracking"])
    try:
        merge_results.main(["--preset", "smoke", str(tmp_path / "m"), str(a), str(a)])
    except SystemExit as exc:
        assert "overlap" in str(exc)
    else:
        raise AssertionError("overlapping parts were merged")


def test_a_part_from_before_a_config_key_gets_it_only_when_asked(tmp_path: Path) -> None:
    a = _report(tmp_path, "a", ["tracking"])
    doc = json.loads((a / "results.json").read_text())
    for cfg in [doc["config"], *(r["config"] for r in doc["runs"])]:
        del cfg["measurement"]["fixes_per_step"]  # as written before the key existed
    (a / "results.json").write_text(json.dumps(doc))
    merge_results.main(["--preset", "smoke", str(tmp_path / "plain"), str(a)])
    plain = json.loads((tmp_path / "plain" / "results.json").read_text())
    assert all("fixes_per_step" not in r["config"]["measurement"] for r in plain["runs"])
    merge_results.main(["--preset", "smoke", "--fill-config-defaults", str(tmp_path / "filled"), str(a)])
    filled = json.loads((tmp_path / "filled" / "results.json").read_text())
    assert all(r["config"]["measurement"]["fixes_per_step"] == 1 for r in filled["runs"])
    assert "measurement.fixes_per_step" in filled["experiment"]["notes"][-1]
