"""The closed-loop episode with real pybullet, GTSAM and the planner: reproducible, frames consistent."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mua_config import ConfigFileError
from planner.config import Policy
from sim.episode import make_scene, plan_seed, run_episode
from sim.experiments import base_config, method_overrides, plan_runs
from sim.local import local_ports
from sim.presets import PRESETS
from sim.report import strip_timing, write_report
from sim.settings import SystemConfig, system_config_from_mapping, system_config_to_dict, to_toml


def _cfg(tmp_path: Path, **tables: dict[str, Any]) -> SystemConfig:
    data: dict[str, dict[str, Any]] = {
        "sim": {"cache_dir": str(tmp_path / "cache")},
        "episode": {"iterations": 3},
        "planner": {"n_samples": 10},
    }
    for k, v in tables.items():
        data[k] = {**data.get(k, {}), **v}
    return system_config_from_mapping(data)


def _run(cfg: SystemConfig, seed: int, scene=None):  # type: ignore[no-untyped-def]
    est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner)
    return run_episode(cfg, est, plan, seed=seed, scene=scene)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):  # type: ignore[no-untyped-def]
    return tmp_path_factory.mktemp("gt")


def test_same_seed_and_config_give_identical_results(cache, tmp_path) -> None:  # type: ignore[no-untyped-def]
    cfg = _cfg(cache)
    scene = make_scene(cfg)
    try:
        a, b = _run(cfg, 7, scene), _run(cfg, 7, scene)
    finally:
        scene.close()
    assert strip_timing(a.to_record()) == strip_timing(b.to_record())
    np.testing.assert_array_equal(a.revealed_centers, b.revealed_centers)
    write_report(tmp_path / "a", [a], cfg)
    write_report(tmp_path / "b", [b], cfg)
    ra = json.loads((tmp_path / "a" / "results.json").read_text())
    rb = json.loads((tmp_path / "b" / "results.json").read_text())
    assert strip_timing(ra) == strip_timing(rb)
    # The record is complete and sane: K + 1 points per curve, completeness grows, timing per stage.
    rec = a.to_record()
    assert len(rec["completeness"]) == 4 and len(rec["plan_ms"]) == 3
    assert all(0.0 < c <= 100.0 for c in rec["completeness"])
    assert np.all(np.diff(rec["completeness"]) >= 0.0)
    assert set(rec["iterations"][1]["timing_ms"]) == {"plan", "estimate", "render", "fuse", "metric", "shape"}
    assert rec["iterations"][1]["reachable"] is True
    # Shape metrics: the true-frame cloud only grows, so its recall never falls; F grows with τ;
    # noise-free returns lie on the surface (precision at 2 cm near 100 %).
    true = [it["shape"]["true"] for it in rec["iterations"]]
    assert rec["shape_taus_m"] == [0.01, 0.02, 0.03, 0.05] and rec["fscore"] == [t["fscore"][1] for t in true]
    for i in range(4):
        assert np.all(np.diff([t["recall"][i] for t in true]) >= 0.0)
    assert all(np.all(np.diff(t["fscore"]) >= 0.0) and t["precision"][1] > 95.0 for t in true)
    assert rec["mean_fscore"] == pytest.approx(np.mean(rec["fscore"][1:]))
    assert 0.0 < rec["final_chamfer_m"] < 0.1


def test_methods_share_the_object_motion_and_measurements_seeds_do_not(cache) -> None:  # type: ignore[no-untyped-def]
    cfg = _cfg(cache, episode={"iterations": 2})
    track = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, policy=Policy.TRACKING))
    rand = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, policy=Policy.RANDOM))
    a, b, c = _run(track, 3).iterations, _run(rand, 3).iterations, _run(track, 4).iterations
    for key in ("object_state", "measurement"):
        assert [it[key] for it in a] == [it[key] for it in b]
        assert [it[key] for it in a] != [it[key] for it in c]
    assert plan_seed(3, 1) != plan_seed(3, 2) and plan_seed(3, 1) == plan_seed(3, 1)


def test_estimated_frame_matches_true_frame_when_measurements_are_exact(cache) -> None:  # type: ignore[no-untyped-def]
    """On a straight line with ~exact measurements the estimated object frame is the true one, so both
    completeness curves agree (and the true-frame curve is the same as without noise)."""
    cfg = _cfg(
        cache,
        trajectory={"kind": "line"},
        measurement={"sigma_m": 1e-4},
        estimator={"meas_sigma": 1e-4, "q_c": 1e-4},
        planner={"policy": "tracking"},
        episode={"iterations": 2, "bootstrap_measurements": 5},
    )
    res = _run(cfg, 0)
    np.testing.assert_allclose(res.completeness_estimated, res.completeness, atol=1.5)
    rec = res.to_record()
    np.testing.assert_allclose(rec["fscore_estimated"], rec["fscore"], atol=1.5)
    assert rec["final_fscore_aligned"] >= rec["final_fscore"] - 3.0  # aligning a right cloud keeps it
    for it in res.iterations:
        np.testing.assert_allclose(
            it["estimated_object_pose"], np.array(it["object_state"])[[0, 1, 4]], atol=2e-3
        )


def test_dropouts_and_delays_are_survived_and_recorded(cache) -> None:  # type: ignore[no-untyped-def]
    cfg = _cfg(
        cache,
        measurement={"dropout_prob": 0.5, "delay_s": 0.3},
        planner={"policy": "tracking"},
        episode={"iterations": 4},
    )
    res = _run(cfg, 1)
    meas = [it["measurement"] for it in res.iterations]
    assert any(m is None for m in meas) and any(m is not None for m in meas)
    for it, m in zip(res.iterations, meas, strict=True):
        if m is not None:
            assert m[0] == pytest.approx(it["t_s"] - 0.3)


def test_config_errors_name_the_key_and_effective_config_round_trips(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigFileError, match=r"episode\.iterations"):
        system_config_from_mapping({"episode": {"iterations": 0}})
    with pytest.raises(ConfigFileError, match=r"episode\.nope: unknown key"):
        system_config_from_mapping({"episode": {"nope": 1}})
    with pytest.raises(ConfigFileError, match=r"planner\.camera differs"):
        system_config_from_mapping({"camera": {"fx": 300.0}, "planner": {"camera": {"fx": 250.0}}})
    cfg = system_config_from_mapping({"camera": {"fx": 300.0}, "trajectory": {"kind": "figure8"}})
    assert cfg.planner.camera.fx == 300.0
    again = system_config_from_mapping(tomllib.loads(to_toml(system_config_to_dict(cfg))))
    assert again == cfg
    assert cfg.limits == pytest.approx((1.0, np.pi / 2))


def test_presets_expand_to_the_paper_grids() -> None:
    runs = plan_runs(PRESETS["paper-process-noise"], base_config(PRESETS["paper-process-noise"]))
    assert len(runs) == 3 * 3 * 10
    qcs = {(r.config["trajectory"]["q_c"], r.config["estimator"]["q_c"]) for r in runs}
    assert qcs == {(0.005, 0.005), (0.010, 0.010), (0.015, 0.015)}
    geo = plan_runs(
        PRESETS["paper-candidate-geometry"], base_config(PRESETS["paper-candidate-geometry"]), seeds=1
    )
    assert {(r.config["planner"]["candidate_shape"], r.method) for r in geo} == {
        (s, m) for s in ("ring", "ellipse") for m in ("random", "mean", "mc40")
    }
    assert method_overrides("mc20") == {"policy": "mc", "n_samples": 20}
    with pytest.raises(ValueError, match="unknown method"):
        method_overrides("greedy")


def test_an_experiment_table_replaces_the_preset_grid() -> None:
    from sim.experiments import customize

    table = tomllib.loads(
        '[experiment]\nmethods = ["mc20", "tracking"]\nseeds = 2\n'
        '[[experiment.settings]]\nlabel = "duck"\noverrides = { sim = { target = "duck" } }\n'
        '[[experiment.settings]]\nlabel = "teddy"\noverrides = { sim = { target = "teddy" } }\n'
    )["experiment"]
    exp = customize(PRESETS["smoke"], table)
    runs = plan_runs(exp, base_config(exp))
    assert [(r.setting, r.method, r.seed) for r in runs][:3] == [
        ("duck", "mc20", 0),
        ("duck", "mc20", 1),
        ("duck", "tracking", 0),
    ]
    assert len(runs) == 8 and {r.config["sim"]["target"] for r in runs} == {"duck", "teddy"}
    with pytest.raises(ConfigFileError, match=r"experiment\.nope: unknown key"):
        customize(PRESETS["smoke"], {"nope": 1})
    with pytest.raises(ValueError, match="unknown method 'greedy'"):
        customize(PRESETS["smoke"], {"methods": ["greedy"]})
    with pytest.raises(ConfigFileError, match=r"experiment\.settings\[0\]"):
        customize(PRESETS["smoke"], {"settings": [{"overrides": {}}]})
