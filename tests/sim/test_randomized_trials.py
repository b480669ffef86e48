"""Randomized, paired trials: the seed varies the start azimuth and the trajectory phase (when
configured), every preset randomizes them, and the paired tables compare the right methods."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim.experiments import base_config, method_overrides, plan_runs
from sim.presets import PRESETS
from sim.runs import RunSpec, run_one
from sim.settings import system_config_from_mapping, system_config_to_dict
from sim.tables import comparisons, paired_rows, reference_method
from sim.trajectories import TrajectoryConfig, make_trajectory


def test_phase_moves_the_start_along_one_period_at_the_same_speed() -> None:
    cfg = TrajectoryConfig(kind="s_curve")
    k = 2 * math.pi / cfg.wavelength_m
    for phase in (0.0, 0.25, 0.7):
        traj = make_trajectory(cfg, None, (-5.0, 15.0), phase=phase)
        u0 = phase * cfg.wavelength_m
        x, y, vx, vy, _ = traj.state(0.0)
        assert x == pytest.approx(u0, abs=1e-6) and y == pytest.approx(
            cfg.amplitude_m * math.sin(k * u0), abs=1e-6
        )
        assert math.hypot(vx, vy) == pytest.approx(cfg.speed_mps, rel=1e-6)
        a, b = traj.state(4.0), traj.state(4.01)
        assert math.hypot(b[0] - a[0], b[1] - a[1]) == pytest.approx(0.01 * cfg.speed_mps, rel=1e-3)
    with pytest.raises(ValueError, match="phase"):
        make_trajectory(cfg, None, (-5.0, 15.0), phase=1.0)


def _start(tmp_path: Path, seed: int, **over: dict[str, object]) -> tuple[float, float, float]:
    """Start azimuth of the robot relative to the object's heading (rad), and the object's start xy."""
    data = system_config_to_dict(base_config(PRESETS["smoke"]))
    data["sim"]["cache_dir"] = str(tmp_path / "cache")
    data["episode"]["iterations"] = 1
    data["planner"] = {**data["planner"], **method_overrides("tracking")}
    for table, values in over.items():
        data[table] = {**data[table], **values}
    system_config_from_mapping(data)
    rec = run_one(RunSpec(0, "s", "tracking", seed, data)).to_record()
    first = rec["iterations"][0]
    x, y, _, _, yaw = first["object_state"]
    rx, ry, _ = first["robot_pose"]
    rel = (math.atan2(ry - y, rx - x) - yaw + math.pi) % (2 * math.pi) - math.pi
    return rel, x, y


def test_seed_varies_start_azimuth_and_phase_only_when_configured(tmp_path: Path) -> None:
    s_curve = {"kind": "s_curve", "random_phase": True}
    fixed = [
        _start(
            tmp_path,
            s,
            episode={"start_azimuth_jitter_deg": 0.0},
            trajectory={"kind": "s_curve", "random_phase": False},
        )
        for s in (0, 1)
    ]
    for rel, x, y in fixed:  # the paper's start: 90 deg on the object's left, path through the origin
        assert rel == pytest.approx(math.pi / 2, abs=1e-9) and math.hypot(x, y) < 1e-9
    rand = [_start(tmp_path, s, trajectory=s_curve) for s in (0, 1, 2)]
    assert len({round(r[0], 6) for r in rand}) == 3 and len({round(r[1], 6) for r in rand}) == 3
    assert rand[0] == _start(tmp_path, 0, trajectory=s_curve)  # same seed, same scenario


def test_every_preset_randomizes_its_trials() -> None:
    for name, exp in PRESETS.items():
        cfg = base_config(exp)
        assert cfg.episode.start_azimuth_jitter_deg == 180.0, name
        assert cfg.trajectory.random_phase and cfg.sim.depth_noise_sigma_m > 0, name
        assert cfg.measurement.sigma_m > 0, name
    assert PRESETS["paper-measurement-noise"].seeds >= 10
    real = base_config(PRESETS["paper-measurement-noise-real"])
    assert real.episode.dt_s == 3.0 and real.estimator.window == 5
    assert real.trajectory.speed_mps * real.episode.dt_s == pytest.approx(0.5)
    assert method_overrides("mc40-vis") == {"policy": "mc", "n_samples": 40, "visible_frontier_only": True}
    runs = plan_runs(PRESETS["frontier-visibility"], base_config(PRESETS["frontier-visibility"]), seeds=1)
    assert {r.config["planner"]["visible_frontier_only"] for r in runs} == {True, False}


def test_the_real_timing_preset_is_the_one_second_preset_rescaled_in_time() -> None:
    from estimator.motion import process_noise

    one = base_config(PRESETS["paper-measurement-noise"])
    real = base_config(PRESETS["paper-measurement-noise-real"])
    s = real.episode.dt_s / one.episode.dt_s
    q_one = process_noise(one.episode.dt_s, one.estimator.q_c)
    q_real = process_noise(real.episode.dt_s, real.estimator.q_c)
    # positions keep their units, velocities shrink by s: the per-step covariance is the same
    scale = np.diag([1.0, 1.0, s, s])
    np.testing.assert_allclose(scale @ q_real @ scale, q_one, rtol=1e-12)
    assert real.trajectory.q_c == real.estimator.q_c
    for name, exp in PRESETS.items():  # every preset states its range rule
        assert "range_rule" in exp.base.get("planner", {}), name


def test_paired_comparisons_are_by_seed_within_a_setting() -> None:
    assert reference_method(["tracking", "mc10", "mc40"]) == "mc40"
    assert reference_method(["tracking", "mean"]) is None
    assert comparisons(["mc40", "mc40-vis", "nonpredictive", "nonpredictive-vis"]) == [
        ("mc40", "nonpredictive"),
        ("mc40", "nonpredictive-vis"),
        ("mc40-vis", "mc40"),
        ("nonpredictive-vis", "nonpredictive"),
    ]
    rng = np.random.default_rng(0)
    records = []
    for setting in ("a", "b"):
        for seed in range(6):
            base = rng.uniform(50, 70)
            for method, gain in (("mc40", 5.0 if setting == "a" else 0.0), ("tracking", 0.0)):
                v = base + gain
                records.append(
                    {
                        "setting": setting,
                        "method": method,
                        "seed": seed,
                        "final_completeness": v,
                        "mean_completeness": v,
                        "final_completeness_estimated": v,
                        "mean_completeness_estimated": v,
                    }
                )
    rows = {r["setting"]: r for r in paired_rows(records)}
    assert rows["a"]["final"].mean_diff == pytest.approx(5.0) and rows["a"]["final"].n_better == 6
    assert rows["a"]["final"].p_wilcoxon == pytest.approx(2 / 2**6)
    assert rows["b"]["final"].mean_diff == 0.0 and rows["b"]["final"].p_wilcoxon == 1.0


def test_run_experiments_script_runs_every_preset() -> None:
    import re

    script = (Path(__file__).resolve().parents[2] / "benchmarks" / "run_experiments.sh").read_text()
    listed = set(re.findall(r"[a-z][a-z-]+", script.split("presets=(", 1)[1].split(")", 1)[0]))
    # a preset with a loop of its own (depth-registration: per object and trajectory) names itself
    listed |= set(re.findall(r"--preset ([a-z][a-z-]+)", script))
    assert listed == set(PRESETS) - {"smoke"}
