"""Map checkpoints: a round trip restores the evidence exactly; torn, foreign, other-version and
other-config files are refused with their reason and never yield a map."""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import numpy as np
import pytest
from mapping_render import box_mesh, render_depth, ring_pose

from mapping import Camera, Label, MapConfig, VoxelMap
from mapping.checkpoint import MAGIC, CheckpointError, decode, encode, write_atomic

CAM = Camera()


def _fused(cfg: MapConfig, views: int = 3) -> VoxelMap:
    m = VoxelMap.from_config(cfg)
    for k in range(views):
        T = ring_pose(2.0 * np.pi * k / views)
        m.integrate(render_depth([box_mesh((0.3, 0.3, 0.4), (0.0, 0.0, 0.25))], T), CAM.K, T)
    return m


def test_round_trip_restores_the_evidence_and_fusing_goes_on_identically(tmp_path: Path) -> None:
    cfg = MapConfig()
    m = _fused(cfg, views=2)
    path = tmp_path / "map.ckpt"
    write_atomic(path, encode(m, {"frames_fused": 2}))
    back, meta = decode(path.read_bytes(), cfg)
    assert meta == {"frames_fused": 2} and back.n_frames == m.n_frames == 2
    assert np.array_equal(back.log_odds, m.log_odds) and np.array_equal(back.labels, m.labels)
    assert back.count(Label.OCCUPIED) > 0 and back.count(Label.FREE) > 0
    T = ring_pose(1.0)
    depth = render_depth([box_mesh((0.3, 0.3, 0.4), (0.0, 0.0, 0.25))], T)
    m.integrate(depth, CAM.K, T)
    back.integrate(depth, CAM.K, T)
    assert np.array_equal(back.log_odds, m.log_odds) and np.array_equal(back.labels, m.labels)
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was renamed, not left behind


@pytest.mark.parametrize("cut", [0, 10, 100, -1])
def test_a_torn_file_is_refused(cut: int) -> None:
    data = encode(_fused(MapConfig(), views=1))
    with pytest.raises(CheckpointError) as err:
        decode(data[:cut], MapConfig())
    assert err.value.reason == "torn", err.value


def test_a_flipped_byte_is_refused() -> None:
    data = bytearray(encode(_fused(MapConfig(), views=1)))
    data[len(data) // 2] ^= 0xFF
    with pytest.raises(CheckpointError) as err:
        decode(bytes(data), MapConfig())
    assert err.value.reason == "torn"


def test_a_foreign_file_and_another_version_are_refused() -> None:
    data = encode(_fused(MapConfig(), views=1))
    with pytest.raises(CheckpointError) as err:
        decode(b"PK\x03\x04" + data[4:], MapConfig())
    assert err.value.reason == "foreign"
    other = MAGIC + struct.pack("<H", 99) + data[len(MAGIC) + 2 :]
    with pytest.raises(CheckpointError) as err:
        decode(other, MapConfig())
    assert err.value.reason == "version"


@pytest.mark.parametrize(
    "change", [{"half_extent_xy": 0.5}, {"resolution": 0.05}, {"log_odds_hit": 0.7}, {"z_max": 1.0}]
)
def test_a_checkpoint_for_another_map_is_refused(change: dict[str, float]) -> None:
    data = encode(_fused(MapConfig(), views=1))
    with pytest.raises(CheckpointError) as err:
        decode(data, dataclasses.replace(MapConfig(), **change))
    assert err.value.reason == "config"
