"""The viewer: a do-nothing object when off; a rerun recording with the episode's entity paths when on."""

from __future__ import annotations

from pathlib import Path

import pytest

from bridge.errors import SettingsError
from bridge.viewer import NullViewer, ViewerSpec, make_viewer


def test_spec_parsing_and_the_null_viewer() -> None:
    assert ViewerSpec.parse(None).kind == "off"
    assert ViewerSpec.parse(["save", "x.rrd"]) == ViewerSpec("save", "x.rrd")
    assert ViewerSpec.parse(["connect", "rerun+http://127.0.0.1:9876/proxy"]).as_args()[1] == "connect"
    for bad in (["save"], ["spawn", "x"], ["window"], ["save", "a", "b"]):
        with pytest.raises(SettingsError):
            ViewerSpec.parse(bad)
    v = make_viewer(ViewerSpec())
    assert isinstance(v, NullViewer) and not v.enabled
    assert v.voxel_map(None, None) is None and v.anything_at_all(1, k=2) is None
    v.close()


def test_an_episode_view_saved_to_rrd(tmp_path: Path) -> None:
    from rerun.chunk import RrdReader

    from bridge.tools.sim_node import _surface_points
    from bridge.viewer.episode_view import ViewedEstimator, ViewedPlanner, log_episode
    from sim.episode import run_episode
    from sim.local import local_ports
    from sim.settings import system_config_from_mapping

    cfg = system_config_from_mapping(
        {"episode": {"iterations": 2}, "planner": {"n_samples": 10, "n_candidates": 24}}
    )
    path = tmp_path / "view.rrd"
    viewer = make_viewer(ViewerSpec("save", str(path)))
    est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner)
    e = ViewedEstimator(est, viewer)
    p = ViewedPlanner(plan, viewer, e, cfg.map, cfg.planner, (cfg.camera.width, cfg.camera.height))
    viewed = run_episode(cfg, e, p, seed=1)
    log_episode(viewer, viewed, _surface_points(cfg))
    viewer.close()
    # the view changes nothing: the same episode without it gives the same numbers
    est2, plan2 = local_ports(cfg.estimator, cfg.map, cfg.planner)
    assert run_episode(cfg, est2, plan2, seed=1).completeness == viewed.completeness
    paths = set(RrdReader(str(path)).store().schema().entity_paths())
    expected = {
        "/world/estimate/map/occupied",
        "/world/estimate/map/free",
        "/world/estimate/map/frontier",
        "/world/estimate/proxy/frontier",
        "/world/estimate/proxy/occupied",
        "/world/candidates",
        "/world/view",
        "/world/camera",
        "/world/camera/depth",
        "/world/belief/current/ellipse",
        "/world/belief/predicted/samples",
        "/world/measurement",
        "/world/robot",
        "/world/truth",
        "/world/truth/points",
        "/metrics/completeness",
        "/metrics/completeness_estimated",
    }
    assert expected <= paths, sorted(expected - paths)
