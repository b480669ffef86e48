"""Frontier extraction on a labelled voxel grid (6-connectivity, vectorized with array shifts).

Two rules:

- ``"boundary"`` (the paper): an unknown voxel 6-adjacent to an observed (free or occupied) voxel,
  i.e. the boundary between the observed region and the unknown region.
- ``"free_occupied"`` (the authors' reference code): an unknown voxel 6-adjacent to at least one free
  voxel and at least one occupied voxel, i.e. unknown space at the rim of an observed surface.

Voxels outside the grid count as unknown, so the grid border never creates frontier by itself.

Measured (issue 3): ``"boundary"`` gives the higher completeness, so it is the default. Closed loop,
bunny, ``cv_random`` with q_c = 0.010, sigma = 0.10 m, 10 seeds, final Comp (true object frame),
mean ± std: mc40 69.2 ± 5.5 % (boundary) vs 58.9 ± 7.0 % (free_occupied); mean policy 66.0 ± 5.0 %
vs 59.9 ± 7.4 %. After one episode (seed 0) the narrow rule leaves 68 frontier voxels against 2,417
occupied ones, so the score is dominated by the occupied penalty and stops seeking new surface; the
boundary rule keeps 1,890, of which 1,576 lie above z = 0.95 m, out of sight of a level camera at
0.3 m (the rule still wins in closed loop with them counted). Reproduce with
``mua-nbv experiment --preset paper-process-noise --config configs/frontier-rule.toml``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from mapping.errors import InvalidInputError

FrontierRule = Literal["boundary", "free_occupied"]
FRONTIER_RULES: tuple[str, ...] = ("boundary", "free_occupied")

# Label values (mirrors mapping.voxel_map.Label, kept here so this module stands alone).
_UNKNOWN, _FREE, _OCCUPIED = 0, 1, 2


def dilate6(mask: np.ndarray) -> np.ndarray:
    """Voxels (nx, ny, nz) that are in ``mask`` or 6-adjacent to a voxel of it."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    out[:, :, 1:] |= mask[:, :, :-1]
    out[:, :, :-1] |= mask[:, :, 1:]
    return out


def frontier_mask(labels: np.ndarray, rule: str = "boundary") -> np.ndarray:
    """Boolean (nx, ny, nz) frontier mask of a label grid (nx, ny, nz) under ``rule``."""
    if labels.ndim != 3:
        raise InvalidInputError(f"labels must be a 3-D grid, got shape {labels.shape}")
    unknown = labels == _UNKNOWN
    if rule == "boundary":
        return unknown & dilate6(~unknown)
    if rule == "free_occupied":
        return unknown & dilate6(labels == _FREE) & dilate6(labels == _OCCUPIED)
    raise InvalidInputError(f"unknown frontier rule {rule!r} (known: {', '.join(FRONTIER_RULES)})")
