"""Voxelized completeness: closed-form cases, the documented shift behaviour, properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapping import InvalidInputError, completeness, voxelize

RES = 0.03


def sphere_points(n: int = 200_000, radius: float = 0.3, seed: int = 0) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return radius * v / np.linalg.norm(v, axis=1, keepdims=True) + np.array([0.01, -0.02, 0.5])


def plane_patch(height: float, n_vox: int = 10, per_vox: int = 6) -> np.ndarray:
    """Dense points on z = height over x, y in [0, n_vox * RES) (strictly inside the patch's voxels)."""
    g = (np.arange(n_vox * per_vox) + 0.5) * RES / per_vox
    x, y = np.meshgrid(g, g, indexing="ij")
    return np.column_stack((x.ravel(), y.ravel(), np.full(x.size, height)))


def test_voxelize_uses_floor_keys_on_the_frame_origin() -> None:
    pts = np.array([[0.0, 0.0, 0.0], [0.029, 0.001, 0.015], [-0.001, 0.0, 0.0], [0.031, -0.031, 0.06]])
    keys = voxelize(pts, RES)
    assert keys.dtype == np.int64
    assert {tuple(k) for k in keys} == {(0, 0, 0), (-1, 0, 0), (1, -2, 2)}
    assert voxelize(np.zeros((0, 3)), RES).shape == (0, 3)


def test_a_cloud_is_complete_against_itself() -> None:
    gt = sphere_points()
    assert completeness(gt, gt, RES) == 100.0
    extra = np.random.default_rng(1).uniform(-1.0, 1.0, size=(5000, 3))
    assert completeness(np.vstack((extra, gt)), gt, RES) == 100.0  # extra points never cost completeness


def test_half_a_sphere_shell_is_about_half_complete() -> None:
    gt = sphere_points()
    half = gt[gt[:, 0] > 0.01]
    comp = completeness(half, gt, RES)
    # Voxels straddling the cut plane count for both halves: a little above 50.
    assert 49.0 < comp < 56.0


def test_empty_reconstruction_scores_zero_and_empty_ground_truth_raises() -> None:
    assert completeness(np.zeros((0, 3)), sphere_points(1000), RES) == 0.0
    with pytest.raises(InvalidInputError, match="empty"):
        completeness(sphere_points(1000), np.zeros((0, 3)), RES)


def test_common_whole_voxel_shift_is_neutral() -> None:
    gt = sphere_points(20_000)
    rec = gt[gt[:, 2] > 0.55]
    base = completeness(rec, gt, RES)
    shift = np.array([3, -7, 11]) * RES
    assert completeness(rec + shift, gt + shift, RES) == pytest.approx(base, abs=0.2)


def test_relative_normal_shift_of_a_layer_flips_at_the_voxel_boundary() -> None:
    """A flat layer at 0.4 voxel into its layer survives -0.4 < delta / res < 0.6 and is lost beyond."""
    h = 10 * RES + 0.4 * RES
    gt = plane_patch(h)
    for frac, expected in [
        (-0.35, 100.0),
        (0.0, 100.0),
        (0.55, 100.0),
        (-0.45, 0.0),
        (0.65, 0.0),
        (1.0, 0.0),
    ]:
        assert completeness(plane_patch(h + frac * RES), gt, RES) == expected, frac


def test_relative_in_plane_sub_voxel_shift_keeps_a_layer_complete() -> None:
    gt = plane_patch(10.5 * RES)
    for frac in (0.1, 0.5, 0.9):
        shifted = gt + np.array([frac * RES, 0.0, 0.0])
        assert completeness(shifted, gt, RES) == 100.0
        # The other way round the shifted cloud's extra border column is not in the ground truth.
        assert completeness(gt, shifted, RES) == pytest.approx(100.0 * 10 / 11)


def test_common_sub_voxel_shift_rebins_both_clouds() -> None:
    """Not neutral: two points sharing a voxel can be split apart by a common half-voxel shift."""
    gt = np.array([[0.005, 0.0, 0.0], [0.025, 0.0, 0.0]])
    rec = gt[:1]
    assert completeness(rec, gt, RES) == 100.0
    shift = np.array([0.01, 0.0, 0.0])
    assert completeness(rec + shift, gt + shift, RES) == 50.0


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 300), res=st.floats(0.005, 0.5))
def test_completeness_matches_python_sets(seed: int, n: int, res: float) -> None:
    rng = np.random.default_rng(seed)
    gt = rng.uniform(-1.0, 1.0, size=(n, 3))
    rec = np.vstack((gt[rng.random(n) < 0.5], rng.uniform(-1.0, 1.0, size=(n // 2, 3))))
    g = {tuple(np.floor(p / res).astype(int)) for p in gt}
    r = {tuple(np.floor(p / res).astype(int)) for p in rec}
    assert completeness(rec, gt, res) == pytest.approx(100.0 * len(g & r) / len(g))
    assert 0.0 <= completeness(rec, gt, res) <= 100.0


@pytest.mark.parametrize("res", [0.0, -0.03, np.nan, np.inf])
def test_bad_resolution_raises(res: float) -> None:
    with pytest.raises(InvalidInputError, match="resolution"):
        completeness(sphere_points(10), sphere_points(10), res)


def test_bad_point_arrays_raise() -> None:
    with pytest.raises(InvalidInputError, match=r"\(M, 3\)"):
        voxelize(np.zeros((4, 2)), RES)
    with pytest.raises(InvalidInputError, match="non-finite"):
        completeness(np.array([[np.nan, 0.0, 0.0]]), sphere_points(10), RES)


def test_clouds_kilometres_apart_use_the_row_wise_path_with_the_same_answer() -> None:
    gt = sphere_points(5000)
    far = np.array([[1.0e5, 0.0, 0.0]])
    near_rec = gt[gt[:, 2] > 0.5]
    expected = completeness(near_rec, gt, RES)
    assert completeness(np.vstack((near_rec, far)), np.vstack((gt, far)), RES) == pytest.approx(
        100.0 * (len(voxelize(near_rec, RES)) + 1) / (len(voxelize(gt, RES)) + 1)
    )
    assert 0.0 < expected < 100.0
    keys = voxelize(np.vstack((gt, far)), RES)
    assert len(keys) == len(voxelize(gt, RES)) + 1 and tuple(keys[-1]) == (int(1.0e5 / RES), 0, 0)
    assert np.all(np.diff(voxelize(gt, RES)[:, 0]) >= 0)


def test_packed_voxel_keys_round_trip_keep_row_order_and_refuse_what_does_not_fit() -> None:
    from mapping.metrics import pack_keys, packable, unpack_keys

    rng = np.random.default_rng(4)
    keys = rng.integers(-(1 << 20), 1 << 20, size=(500, 3))
    keys[:2] = [[-(1 << 20)] * 3, [(1 << 20) - 1] * 3]  # both ends of the range
    codes = pack_keys(keys)
    np.testing.assert_array_equal(unpack_keys(codes), keys)
    order = np.lexsort(keys.T[::-1])  # lexicographic by x, then y, then z
    np.testing.assert_array_equal(np.argsort(codes, kind="stable"), order)
    assert not packable(np.array([[1 << 20, 0, 0]])) and packable(np.zeros((0, 3), np.int64))
    with pytest.raises(InvalidInputError, match="cannot be packed"):
        pack_keys(np.array([[0, -(1 << 20) - 1, 0]]))
    far = np.array([[4e4, 0.0, 0.0], [4e4, 0.0, 0.0], [4e4 + RES, 0.0, 0.0]])  # beyond the packed range
    assert voxelize(far, RES).shape == (2, 3) and completeness(far, far, RES) == 100.0
