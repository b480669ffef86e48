"""Map checkpoints: a voxel map (its evidence) as bytes, and an atomic write to disk.

Layout (little-endian): ``MAGIC`` (8 bytes), format version (u16), header length (u32), the header (UTF-8
JSON: the map's config fingerprint, the caller's counters), the body (zlib of the log-odds as float32 and
the observed flags as packed bits, C order), and the SHA-256 of everything before it (32 bytes). Labels
are not stored: they follow from log-odds and observed. ``decode`` refuses, with ``CheckpointError`` and
a one-word reason, a file that is torn or corrupt (``torn``: too short or checksum mismatch), not a map
checkpoint (``foreign``), of another format version (``version``) or made with another map geometry or
evidence rule (``config``); it never returns a partly restored map.

``write_atomic`` writes a temporary file beside the target, fsyncs it, renames it over the target and
fsyncs the folder: a crash at any point leaves either the old checkpoint or the new one, whole.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from mapping.voxel_map import MapConfig, VoxelMap

MAGIC = b"MUAMAP\x00\x01"
VERSION = 1
_HEAD = struct.Struct("<8sHI")
_DIGEST = 32


class CheckpointError(ValueError):
    """A checkpoint refused; ``reason`` is one of ``torn``, ``foreign``, ``version``, ``config``."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(f"{reason}: {message}")
        self.reason = reason


def fingerprint(cfg: MapConfig) -> dict[str, Any]:
    """What a map's evidence depends on: geometry (bounds, voxel size, shape) and the evidence rule."""
    return {
        "resolution": cfg.resolution,
        "half_extent_xy": cfg.half_extent_xy,
        "z_min": cfg.z_min,
        "z_max": cfg.z_max,
        "shape": list(cfg.shape),
        "max_range_m": cfg.max_range_m,
        "log_odds": [cfg.log_odds_hit, cfg.log_odds_miss, cfg.log_odds_min, cfg.log_odds_max],
        "surface_margin_vox": cfg.surface_margin_vox,
    }


def encode(voxel_map: VoxelMap, meta: dict[str, Any] | None = None) -> bytes:
    """The checkpoint bytes of ``voxel_map`` with the JSON-able ``meta`` (the caller's counters)."""
    header = json.dumps(
        {"fingerprint": fingerprint(voxel_map.config), "n_frames": voxel_map.n_frames, "meta": meta or {}},
        sort_keys=True,
    ).encode("utf-8")
    # Private arrays read on purpose: the checkpoint is the map's own persistence, in its package.
    log_odds = np.ascontiguousarray(voxel_map._log_odds, dtype="<f4")
    observed = np.packbits(voxel_map._observed)
    body = zlib.compress(log_odds.tobytes() + observed.tobytes(), 1)
    head = _HEAD.pack(MAGIC, VERSION, len(header)) + header + body
    return head + hashlib.sha256(head).digest()


def decode(data: bytes, cfg: MapConfig) -> tuple[VoxelMap, dict[str, Any]]:
    """``(map, meta)`` from checkpoint bytes for a map configured as ``cfg``; refused: ``CheckpointError``."""
    if len(data) < _HEAD.size + _DIGEST:
        raise CheckpointError("torn", f"{len(data)} bytes, shorter than any checkpoint")
    magic, version, n_header = _HEAD.unpack_from(data)
    if magic != MAGIC:
        raise CheckpointError("foreign", "not a map checkpoint (wrong magic bytes)")
    if version != VERSION:
        raise CheckpointError("version", f"format version {version}, this build reads {VERSION}")
    if hashlib.sha256(data[:-_DIGEST]).digest() != data[-_DIGEST:]:
        raise CheckpointError("torn", "checksum mismatch (truncated or corrupt)")
    try:
        header = json.loads(data[_HEAD.size : _HEAD.size + n_header])
        raw = zlib.decompress(data[_HEAD.size + n_header : -_DIGEST])
    except (ValueError, zlib.error) as exc:
        raise CheckpointError("torn", f"unreadable header or body ({exc})") from exc
    if header.get("fingerprint") != json.loads(json.dumps(fingerprint(cfg))):
        raise CheckpointError("config", "made for another map geometry or evidence rule")
    n = math.prod(cfg.shape)
    n_bits = (n + 7) // 8
    if len(raw) != 4 * n + n_bits:
        raise CheckpointError("torn", f"body of {len(raw)} bytes, expected {4 * n + n_bits}")
    log_odds = np.frombuffer(raw, dtype="<f4", count=n).astype(np.float32)
    observed = np.unpackbits(np.frombuffer(raw, dtype=np.uint8, offset=4 * n), count=n).astype(bool)
    if not np.all(np.isfinite(log_odds)):
        raise CheckpointError("torn", "non-finite log-odds")
    m = VoxelMap.from_config(cfg)
    m._log_odds = log_odds
    m._observed = observed
    m._labels = np.where(observed, np.where(log_odds > 0, 2, 1), 0).astype(np.uint8)
    m.n_frames = int(header.get("n_frames", 0))
    meta = header.get("meta", {})
    return m, meta if isinstance(meta, dict) else {}


def write_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a crash leaves the old file or the new one, never a torn one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def restore_into(voxel_map: VoxelMap, data: bytes) -> dict[str, Any]:
    """Overwrite ``voxel_map``'s evidence with the checkpoint's (same object: holders of it keep it);
    returns the checkpoint's meta. Refused (``CheckpointError``): the map is left unchanged."""
    m, meta = decode(data, voxel_map.config)
    voxel_map._log_odds[:] = m._log_odds
    voxel_map._observed[:] = m._observed
    voxel_map._labels[:] = m._labels
    voxel_map.n_frames = m.n_frames
    return meta
