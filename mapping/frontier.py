"""Frontier extraction on a labelled voxel grid (6-connectivity, vectorized with array shifts).

Two rules:

- ``"boundary"`` (the paper): an unknown voxel 6-adjacent to an observed (free or occupied) voxel,
  i.e. the boundary between the observed region and the unknown region.
- ``"free_occupied"`` (the authors' reference code): an unknown voxel 6-adjacent to at least one free
  voxel and at least one occupied voxel, i.e. unknown space at the rim of an observed surface.

Voxels outside the grid count as unknown, so the grid border never creates frontier by itself.

``"boundary"`` is the default because it gives the higher completeness in closed loop: see
``docs/frontier-rule.md`` and ``results/frontier-rule/``.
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
