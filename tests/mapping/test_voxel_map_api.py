"""VoxelMap housekeeping: reset, copies, the config round trip through the strict TOML loader."""

from __future__ import annotations

import numpy as np
import pytest
from mapping_render import box_mesh, render_depth, ring_pose

from mapping import Camera, Label, MapConfig, VoxelMap
from mua_config import ConfigFileError, from_mapping, to_dict

CAM = Camera()


def fused_map() -> VoxelMap:
    m = VoxelMap()
    T = ring_pose(1.1)
    m.integrate(render_depth([box_mesh((0.3, 0.3, 0.4), (0.0, 0.0, 0.25))], T), CAM.K, T)
    return m


def test_reset_forgets_everything() -> None:
    m = fused_map()
    assert m.count(Label.OCCUPIED) > 0 and m.n_frames == 1
    m.reset()
    assert np.all(m.labels == Label.UNKNOWN) and np.all(m.log_odds == 0.0) and m.n_frames == 0
    assert len(m.frontier()) == 0 and len(m.centers(Label.FREE)) == 0


def test_copies_are_independent_and_keep_the_evidence() -> None:
    m = fused_map()
    c = m.copy()
    assert np.array_equal(c.labels, m.labels) and np.array_equal(c.log_odds, m.log_odds)
    c.reset()
    assert m.count(Label.OCCUPIED) > 0
    fo = m.with_frontier_rule("free_occupied")
    assert np.array_equal(fo.labels, m.labels) and fo.config.frontier_rule == "free_occupied"
    assert 0 < len(fo.frontier()) < len(m.frontier())


def test_counts_and_centers_partition_the_grid() -> None:
    m = fused_map()
    total = sum(m.count(label) for label in Label)
    assert total == int(np.prod(m.shape))
    occ = m.centers(Label.OCCUPIED)
    assert np.all(m.label_at(occ) == Label.OCCUPIED)
    assert np.all((occ >= m.origin) & (occ <= m.origin + np.array(m.shape) * m.resolution))


def test_map_config_loads_from_a_toml_table_and_round_trips() -> None:
    cfg = from_mapping(MapConfig, {"resolution": 0.05, "frontier_rule": "free_occupied"}, "map")
    assert cfg == MapConfig(resolution=0.05, frontier_rule="free_occupied")
    assert from_mapping(MapConfig, to_dict(cfg), "map") == cfg
    assert VoxelMap.from_config(cfg).shape == (32, 32, 26)
    with pytest.raises(ConfigFileError, match=r"map\.frontier_rule"):
        from_mapping(MapConfig, {"frontier_rule": "nearest"}, "map")
    with pytest.raises(ConfigFileError, match=r"map\.voxel"):
        from_mapping(MapConfig, {"voxel": 0.03}, "map")
