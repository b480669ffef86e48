"""Surface ground truth (area-weighted, seeded, ground contact left out) and the fine first-return cloud."""

from __future__ import annotations

import numpy as np
import pytest

from sim.ground_truth import sample_surface
from sim.meshes import TargetMesh, load_target
from sim.metrics import FirstReturns


def _two_squares() -> TargetMesh:
    """A 0.2 m square at z = 0.1 and a 0.4 m square at z = 0.5 (4x the area), and one on the ground."""
    v, t = [], []
    for side, z in ((0.2, 0.1), (0.4, 0.5), (0.3, 0.0)):
        base = len(v)
        v += [(0, 0, z), (side, 0, z), (side, side, z), (0, side, z)]
        t += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return TargetMesh("squares", np.array(v, dtype=float), np.array(t), 0.5)


def test_samples_are_area_weighted_on_the_faces_and_leave_out_the_ground() -> None:
    pts = sample_surface(_two_squares(), spacing_m=0.005, seed=3)
    assert len(pts) == round((0.2**2 + 0.4**2) / 0.005**2)  # the ground square adds nothing
    low, high = pts[pts[:, 2] == 0.1], pts[pts[:, 2] == 0.5]
    assert len(low) + len(high) == len(pts)
    assert len(high) / len(low) == pytest.approx(4.0, rel=0.05)
    assert np.all((low[:, :2] >= 0) & (low[:, :2] <= 0.2))
    assert np.all((high[:, :2] >= 0) & (high[:, :2] <= 0.4))
    # Uniform within a face: the four quadrants of the big square hold a quarter each.
    quadrant = (high[:, 0] > 0.2).astype(int) * 2 + (high[:, 1] > 0.2)
    assert np.bincount(quadrant, minlength=4) / len(high) == pytest.approx([0.25] * 4, abs=0.02)


def test_same_seed_same_points_and_the_bunny_spacing_reaches_every_surface_point() -> None:
    bunny = load_target("bunny", 0.9)
    a, b = sample_surface(bunny), sample_surface(bunny)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[:100], sample_surface(bunny, seed=1)[:100])
    from scipy.spatial import cKDTree

    # Another sample of the same surface stands in for "every surface point": within 1 cm of a sample.
    probe = sample_surface(bunny, spacing_m=0.02, seed=9)
    d, _ = cKDTree(a).query(probe)
    assert np.median(d) < 0.0025 and np.max(d) < 0.01
    with pytest.raises(ValueError, match="spacing"):
        sample_surface(bunny, spacing_m=0.0)


def test_first_returns_keep_one_real_return_per_cell_deterministically() -> None:
    fr = FirstReturns(0.005)
    first = np.array([[0.0011, 0.0, 0.0], [0.0012, 0.0, 0.0], [0.0101, 0.0, 0.0]])
    assert fr.add(first) == 2
    assert fr.add(np.array([[0.0013, 0.0, 0.0], [0.02, 0.0, 0.0]])) == 1  # the first cell is kept
    np.testing.assert_array_equal(fr.points(), [[0.0011, 0.0, 0.0], [0.0101, 0.0, 0.0], [0.02, 0.0, 0.0]])
    assert fr.add(np.zeros((0, 3))) == 0 and fr.add(np.array([[1e9, 0.0, 0.0]])) == 0 and len(fr) == 3
