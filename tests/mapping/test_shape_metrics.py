"""Shape metrics on closed-form cases (spheres offset, shifted, half observed) and random properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapping.errors import InvalidInputError
from mapping.shape_metrics import ShapeScorer, curve_area, shape_scores

R = 0.1  # sphere radius (m)
TAUS = (0.005, 0.01, 0.03, 0.05)


def _sphere(n: int, seed: int, radius: float = R) -> np.ndarray:
    """``n`` points (n, 3) uniform on a sphere about the origin (area-uniform: normalised Gaussians)."""
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return radius * v / np.linalg.norm(v, axis=1, keepdims=True)


# 40 000 points on 0.126 m²: 1.8 mm mean spacing, so sampling moves a distance by about a millimetre.
GT = _sphere(40_000, 0)


def test_a_radially_offset_sphere_scores_zero_below_the_offset_and_its_chamfer_is_the_offset() -> None:
    d = 0.02
    rec = GT * (R + d) / R  # every point moved d along its normal: its nearest ground truth is d away
    s = shape_scores(rec, GT, TAUS)
    assert s.precision[:2] == (0.0, 0.0) and s.recall[:2] == (0.0, 0.0) and s.fscore[:2] == (0.0, 0.0)
    assert s.precision[2:] == (100.0, 100.0) and s.recall[2:] == (100.0, 100.0)
    assert s.accuracy_m == pytest.approx(d, abs=1e-12) and s.completion_m == pytest.approx(d, abs=1e-12)
    assert s.chamfer_m == pytest.approx(d, abs=1e-12)  # the mean of accuracy and completion


def _shifted_fraction(tau: float, d: float) -> float:
    """Fraction (%) of a sphere shifted by d whose distance to the original sphere is below tau: the
    point at polar angle θ from the shift is at | sqrt(r² + d² + 2 r d cos θ) - r |, cos θ uniform."""
    lo = ((R - tau) ** 2 - R**2 - d**2) / (2 * R * d)
    hi = ((R + tau) ** 2 - R**2 - d**2) / (2 * R * d)
    return 100.0 * (min(hi, 1.0) - max(lo, -1.0)) / 2.0


@pytest.mark.parametrize("d", [0.004, 0.02, 0.04])
def test_a_shifted_sphere_is_exact_beyond_the_shift_and_follows_the_closed_form_below(d: float) -> None:
    rec = _sphere(40_000, 1) + np.array([d, 0.0, 0.0])
    s = shape_scores(rec, GT, TAUS)
    for tau, p, r, f in zip(TAUS, s.precision, s.recall, s.fscore, strict=True):
        if tau > d:
            assert p == 100.0 and r == 100.0 and f == 100.0
        else:  # the ground truth's sampling adds ~1 mm to some distances: slightly fewer within τ
            expected = _shifted_fraction(tau, d)  # 25 % at τ = d/4, 50 % at τ = d/2
            assert expected - 2.5 < p < expected + 1.0 and expected - 2.5 < r < expected + 1.0
    # The mean distance of the shifted sphere to the original is d/2 (|d cos θ|, cos θ uniform).
    assert s.chamfer_m == pytest.approx(d / 2, abs=1.2e-3)


def test_a_half_observed_sphere_has_full_precision_and_half_recall() -> None:
    rec = _sphere(40_000, 2)
    rec = rec[rec[:, 0] > 0.0]
    s = shape_scores(rec, GT, TAUS)
    for tau, p, r in zip(TAUS, s.precision, s.recall, strict=True):
        # A ground-truth point at angle φ past the rim is 2 r sin(φ/2) from the observed half.
        expected = 50.0 + 50.0 * math.sin(2.0 * math.asin(min(tau / (2 * R), 1.0)))
        assert p == pytest.approx(100.0, abs=0.5 if tau < 0.01 else 1e-9)
        assert r == pytest.approx(expected, abs=1.5)
    assert s.recall[0] == pytest.approx(50.0 + 2.5, abs=1.5)  # ≈ 50 % at small τ
    assert s.accuracy_m < 1.5e-3 < s.completion_m


def test_empty_inputs_give_defined_values() -> None:
    empty = np.zeros((0, 3))
    s = shape_scores(empty, GT)
    assert s.precision == s.recall == s.fscore == (0.0,) * 4
    assert math.isnan(s.accuracy_m) and math.isinf(s.completion_m) and math.isinf(s.chamfer_m)
    assert s.to_record()["accuracy_m"] is None and s.to_record()["chamfer_m"] is None
    g = shape_scores(GT, empty)
    assert g.fscore == (0.0,) * 4 and math.isinf(g.accuracy_m) and math.isnan(g.completion_m)
    both = shape_scores(empty, empty)
    assert both.fscore == (0.0,) * 4 and math.isnan(both.chamfer_m) and both.n_points == 0
    with pytest.raises(InvalidInputError, match="points"):
        shape_scores(np.zeros((3, 2)), GT)
    with pytest.raises(InvalidInputError, match="non-finite"):
        shape_scores(np.full((2, 3), np.nan), GT)
    with pytest.raises(InvalidInputError, match="taus"):
        ShapeScorer(GT, (0.01, -1.0))


def test_a_subsampled_recall_set_keeps_precision_and_near_distances_exact() -> None:
    rec = _sphere(8_000, 3) * 1.03 + np.array([0.01, 0.0, 0.0])
    exact = ShapeScorer(GT, TAUS).score(rec)
    fast = ShapeScorer(GT, TAUS, recall_points=GT[::4]).score(rec)
    assert fast.precision == exact.precision  # the dense pass decides every τ
    assert 0.0 <= fast.accuracy_m - exact.accuracy_m < 1e-3  # far distances a little long, never short
    np.testing.assert_allclose(fast.recall, exact.recall, atol=1.5)


def test_curve_area_is_the_mean_over_the_planning_iterations() -> None:
    assert curve_area([10.0, 20.0, 40.0]) == 30.0
    assert curve_area([5.0, None, 7.0]) == 7.0
    assert math.isnan(curve_area([5.0]))


def _rigid(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q)), rng.uniform(-5.0, 5.0, 3)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_f_is_symmetric_and_every_score_is_invariant_to_a_common_rigid_motion(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-0.2, 0.2, (int(rng.integers(1, 400)), 3))
    b = a[: max(1, len(a) // 2)] + rng.normal(0.0, rng.uniform(0.001, 0.05), (max(1, len(a) // 2), 3))
    ab, ba = shape_scores(a, b), shape_scores(b, a)
    assert ab.precision == ba.recall and ab.recall == ba.precision
    np.testing.assert_allclose(ab.fscore, ba.fscore, rtol=1e-12)
    assert ab.accuracy_m == ba.completion_m and ab.chamfer_m == pytest.approx(ba.chamfer_m, rel=1e-12)
    rot, t = _rigid(rng)
    moved = shape_scores(a @ rot.T + t, b @ rot.T + t)
    # Distances change by rounding only; a count moves only if a distance sits within 1e-12 of a τ.
    np.testing.assert_allclose(moved.fscore, ab.fscore, atol=100.0 / len(a) + 1e-9)
    assert moved.accuracy_m == pytest.approx(ab.accuracy_m, abs=1e-9)
    assert moved.completion_m == pytest.approx(ab.completion_m, abs=1e-9)


def test_a_capped_precision_sample_estimates_the_whole_cloud() -> None:
    rec = _sphere(40_000, 4) * 1.01
    exact = ShapeScorer(GT, TAUS).score(rec)
    capped = ShapeScorer(GT, TAUS, max_points=5000).score(rec)
    assert capped.n_points == exact.n_points == 40_000 and capped.recall == exact.recall
    np.testing.assert_allclose(capped.precision, exact.precision, atol=2.0)
    assert capped.accuracy_m == pytest.approx(exact.accuracy_m, rel=0.02)
    with pytest.raises(InvalidInputError, match="max_points"):
        ShapeScorer(GT, TAUS, max_points=0)


def test_far_distances_to_a_thinned_cloud_are_a_little_long_and_recall_stays_exact() -> None:
    rec = _sphere(40_000, 5)
    rec = rec[rec[:, 0] > 0.0]  # the unobserved half is up to 2r from it
    exact = ShapeScorer(GT, TAUS).score(rec)
    thin = ShapeScorer(GT, TAUS, far_cell_m=0.01).score(rec)
    assert thin.recall == exact.recall and thin.precision == exact.precision
    assert 0.0 <= thin.completion_m - exact.completion_m < 0.01 * math.sqrt(3)
