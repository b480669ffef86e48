"""``mua-nbv experiment --preset smoke`` end to end in a subprocess (spawned workers), and its report."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np

from mapping import read_points_ply
from sim.report import strip_timing
from sim.runs import RunSpec, run_one
from sim.settings import SCHEMA_VERSION, system_config_from_mapping

ROOT = Path(__file__).resolve().parents[2]


def test_smoke_preset_through_the_cli(tmp_path: Path) -> None:
    cfg_file = tmp_path / "user.toml"
    cfg_file.write_text(f'[sim]\ncache_dir = "{tmp_path / "cache"}"\n')
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "bridge",
        "experiment",
        "--preset",
        "smoke",
        "--seeds",
        "2",
        "--iterations",
        "3",
        "--out",
        str(out),
        "--config",
        str(cfg_file),
        "--workers",
        "2",
        "--no-progress",
    ]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads((out / "results.json").read_text())
    assert doc["schema_version"] == SCHEMA_VERSION and doc["experiment"]["name"] == "smoke"
    runs = doc["runs"]
    assert [(r["method"], r["seed"]) for r in runs] == [
        ("mc10", 0),
        ("mc10", 1),
        ("tracking", 0),
        ("tracking", 1),
    ]
    for r in runs:
        assert (
            len(r["completeness"]) == 4 and len(r["completeness_estimated"]) == 4 and len(r["plan_ms"]) == 3
        )
        assert r["config"]["episode"]["iterations"] == 3 and r["config"]["sim"]["cache_dir"] == str(
            tmp_path / "cache"
        )
    table = (out / "table.md").read_text()
    assert "| default | mc10 | 2 |" in table and "| default | tracking | 2 |" in table
    assert (out / "completeness.png").stat().st_size > 10_000
    plys = sorted(out.glob("reconstruction_*.ply"))
    assert len(plys) == 2
    points, colors = read_points_ply(plys[0])
    assert len(points) > 500 and colors is not None and colors.shape == points.shape
    effective = system_config_from_mapping(tomllib.loads((out / "config.toml").read_text()))
    assert effective.episode.iterations == 3 and effective.trajectory.kind == "cv_random"
    # A worker process and this process compute the same episode, to the last digit.
    first = runs[0]
    spec = RunSpec(0, first["setting"], first["method"], first["seed"], first["config"])
    again = run_one(spec).to_record()
    assert strip_timing(again) == strip_timing(first)
    assert np.isfinite(first["final_completeness"])


def test_cli_rejects_bad_input_with_one_line(tmp_path: Path) -> None:
    base = [sys.executable, "-m", "bridge", "experiment", "--out", str(tmp_path / "o")]
    bad = subprocess.run([*base, "--preset", "nope"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "unknown preset 'nope'" in bad.stderr
    bad = subprocess.run(
        [*base, "--preset", "smoke", "--methods", "greedy"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "unknown method 'greedy'" in bad.stderr
    bad = subprocess.run(
        [*base, "--preset", "smoke", "--trajectory", "spiral"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "trajectory.kind" in bad.stderr
    assert not (tmp_path / "o").exists()
    # Runs that fail at run time (a mesh file that exists but holds no mesh) are reported in
    # results.json and the exit status is 1. (A missing file is refused up front, exit 2.)
    missing = str(tmp_path / "broken.obj")
    Path(missing).write_text("this is not a mesh\n", encoding="utf-8")
    bad = subprocess.run(
        [*base, "--preset", "smoke", "--seeds", "1", "--object", missing, "--workers", "1", "--no-progress"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 1 and "2 of 2 runs failed" in bad.stderr
    doc = json.loads((tmp_path / "o" / "results.json").read_text())
    assert doc["runs"] == [] and [f["method"] for f in doc["failed"]] == ["mc10", "tracking"]


def test_a_failing_run_is_reported_and_does_not_discard_the_others(tmp_path: Path) -> None:
    from sim.experiments import run_experiment
    from sim.report import write_report
    from sim.runs import FailedRun
    from sim.settings import system_config_from_mapping, system_config_to_dict

    good = system_config_to_dict(
        system_config_from_mapping(
            {
                "sim": {"cache_dir": str(tmp_path / "cache")},
                "episode": {"iterations": 1},
                "planner": {"policy": "tracking"},
            }
        )
    )
    bad = {**good, "sim": {**good["sim"], "target": str(tmp_path / "missing.obj")}}
    runs = [RunSpec(0, "default", "tracking", 0, good), RunSpec(1, "default", "tracking", 1, bad)]
    outcomes = run_experiment(runs, workers=2, progress=False)  # the spawned-pool path
    assert not isinstance(outcomes[0], FailedRun) and isinstance(outcomes[1], FailedRun)
    assert outcomes[1].error.startswith("TargetError") and "missing.obj" in outcomes[1].error
    write_report(tmp_path / "out", [outcomes[0]], good, failures=[outcomes[1]])
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    assert len(doc["runs"]) == 1 and doc["failed"][0]["run"] == 1
    assert "1 run(s) failed" in (tmp_path / "out" / "table.md").read_text()
