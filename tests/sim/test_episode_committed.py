"""A committed result re-runs to the last digit: one paper run through today's episode loop."""

from __future__ import annotations

import json
from pathlib import Path

from sim.report import strip_timing
from sim.runs import RunSpec, run_one

RESULTS = Path(__file__).resolve().parents[2] / "results" / "paper-process-noise" / "results.json"


def test_a_committed_paper_run_is_reproduced_exactly(tmp_path: Path) -> None:
    data = json.loads(RESULTS.read_text())
    # tracking: the cheapest policy; every other part of the loop (estimator, fusion, all scores) runs.
    committed = next(r for r in data["runs"] if r["method"] == "tracking" and r["seed"] == 0)
    config = {**committed["config"], "sim": {**committed["config"]["sim"], "cache_dir": str(tmp_path)}}
    spec = RunSpec(committed["run"], committed["setting"], committed["method"], committed["seed"], config)
    again = strip_timing(run_one(spec).to_record())
    again["config"] = committed["config"]  # only the ground-truth cache's folder differs
    assert again == strip_timing(committed)
