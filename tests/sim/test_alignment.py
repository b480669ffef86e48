"""Aligned completeness: a rigidly displaced reconstruction scores (nearly) what it would in place."""

from __future__ import annotations

import math

import numpy as np

from mapping import completeness
from mapping.geometry import planar_T, transform_points
from sim.alignment import GroundTruthAligner
from sim.metrics import voxel_centers

RES = 0.03


def _l_shaped_surface() -> np.ndarray:
    """Dense points on the walls of an L-shaped block (asymmetric: one planar pose fits)."""
    rng = np.random.default_rng(0)
    pts = []
    for x0, x1, y0, y1 in ((-0.3, 0.3, -0.1, 0.1), (0.1, 0.3, 0.1, 0.4)):
        n = 4000
        z = rng.uniform(0.05, 0.6, n)
        side = rng.integers(0, 4, n)
        u = rng.uniform(0, 1, n)
        x = np.where(side == 0, x0, np.where(side == 1, x1, x0 + u * (x1 - x0)))
        y = np.where(side == 2, y0, np.where(side == 3, y1, y0 + u * (y1 - y0)))
        pts.append(np.column_stack((x, y, z)))
    return np.vstack(pts)


def test_displaced_reconstruction_is_aligned_back() -> None:
    gt = voxel_centers(_l_shaped_surface(), RES)
    seen = gt[gt[:, 1] < 0.2]  # a partial reconstruction
    in_place = completeness(seen, gt, RES)
    aligner = GroundTruthAligner(gt, RES)
    for dx, dy, deg in ((0.08, -0.05, 12.0), (-0.1, 0.06, -35.0)):
        moved = transform_points(planar_T(dx, dy, math.radians(deg)), seen)
        raw = completeness(moved, gt, RES)
        aligned, pose = aligner.aligned(moved)
        assert raw < 0.5 * in_place
        assert aligned > 0.85 * in_place
        assert abs(math.degrees(pose[2]) + deg) < 3.0  # the undoing rotation


def test_aligned_is_never_below_the_unaligned_value() -> None:
    gt = voxel_centers(_l_shaped_surface(), RES)
    aligner = GroundTruthAligner(gt, RES)
    rng = np.random.default_rng(1)
    junk = rng.uniform(-0.5, 0.5, (300, 3))
    aligned, _ = aligner.aligned(junk)
    assert aligned >= completeness(junk, gt, RES)
    assert aligner.aligned(np.zeros((0, 3)))[0] == 0.0
