"""Robust loss against one 5 m outlier, and bounded graph size over long runs."""

from __future__ import annotations

import numpy as np
import pytest
from est_helpers import GTSAM_BACKENDS, config

from estimator import make_smoother

OUTLIER_STEP = 15


def _position_errors(backend: str, robust: str | None) -> np.ndarray:
    """Straight line at (0.5, 0.2) m/s, sigma 0.1 m, one +5 m outlier in y at step 15."""
    rng = np.random.default_rng(0)
    truth = np.array([[0.5 * k, 0.2 * k] for k in range(25)])
    zs = truth + rng.normal(0.0, 0.1, truth.shape)
    zs[OUTLIER_STEP, 1] += 5.0
    sm = make_smoother(config(backend, robust=robust))
    return np.array([np.linalg.norm(sm.update(float(k), z).position - truth[k]) for k, z in enumerate(zs)])


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
def test_one_5m_outlier_with_and_without_robust_loss(backend: str) -> None:
    plain = _position_errors(backend, None)
    np.testing.assert_allclose(plain, _position_errors("kalman", None), atol=1e-9)  # plain = Kalman
    huber, cauchy = _position_errors(backend, "huber"), _position_errors(backend, "cauchy")
    # Without a robust loss the outlier drags the estimate ~3.8 m and it takes steps to recover.
    assert plain[OUTLIER_STEP] > 3.0 and plain[OUTLIER_STEP + 1] > 1.0
    # Huber bounds its influence (~0.4 m); Cauchy all but ignores it (~0.07 m).
    assert huber[OUTLIER_STEP] < 0.5 and huber[OUTLIER_STEP + 2] < 0.2
    assert cauchy[OUTLIER_STEP] < 0.15 and cauchy[OUTLIER_STEP + 1] < 0.15
    # On clean data all three stay at the noise level.
    for errs in (plain, huber, cauchy):
        assert errs[:OUTLIER_STEP].max() < 0.3 and errs[OUTLIER_STEP + 5:].max() < 0.3


@pytest.mark.parametrize(("backend", "steps"), [("isam2", 3000), ("batch", 2000)])
def test_long_run_keeps_a_bounded_graph(backend: str, steps: int) -> None:
    """findUnusedFactorSlots (isam2) and marginalization keep factors and values constant once the
    window is full: window states (2 values each), window measurements, window-1 motion factors and one
    marginal prior live in at most ~2.3 x window slots."""
    window = 10
    sm = make_smoother(config(backend, window=window))
    rng = np.random.default_rng(1)
    sizes = set()
    for k in range(steps):
        sm.update(float(k), np.array([0.5 * k, 0.0]) + rng.normal(0.0, 0.1, 2))
        if k >= 2 * window and k % 50 == 0:
            sizes.add(tuple(sm.core.graph_size().values()))  # type: ignore[attr-defined]
    (slots, factors, values), = sizes  # one constant size over the whole run
    assert values == 2 * window and factors == 2 * window and slots <= 3 * window


def _robust_track(
    backend: str, robust: str | None, R: np.ndarray, rot: np.ndarray, jump: np.ndarray
) -> np.ndarray:
    """Last position of a straight track along rot @ x (0.5 m/s, noiseless) whose last fix jumps by
    rot @ jump, every fix with covariance rot R rot^T."""
    sm = make_smoother(config(backend, robust=robust))
    cov = rot @ R @ rot.T
    for k in range(8):
        sm.update(float(k), rot @ np.array([0.5 * k, 0.0]), cov=cov)
    return sm.update(8.0, rot @ (np.array([4.0, 0.0]) + jump), cov=cov).position


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
def test_robust_loss_judges_residuals_in_the_units_of_the_full_covariance(backend: str) -> None:
    """R = diag(0.5^2, 0.05^2): a 0.6 m jump along x is 1.2 sigma, an inlier (Huber = Gaussian = Kalman),
    whereas with sigma = 0.05 m on both axes the same jump is 12 sigma and Huber departs from Kalman."""
    R, iso, jump, eye = np.diag([0.25, 0.0025]), 0.0025 * np.eye(2), np.array([0.6, 0.0]), np.eye(2)
    np.testing.assert_allclose(
        _robust_track(backend, "huber", R, eye, jump), _robust_track("kalman", None, R, eye, jump), atol=1e-9
    )
    diff = _robust_track(backend, "huber", iso, eye, jump) - _robust_track("kalman", None, iso, eye, jump)
    assert np.abs(diff).max() > 1e-3


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
@pytest.mark.parametrize("robust", ["huber", "cauchy"])
def test_robust_full_covariance_is_rotation_equivariant(backend: str, robust: str) -> None:
    """The isotropic WNOA prior and a Mahalanobis robust loss commute with rotations: rotating every fix
    and its covariance rotates the estimate (an outlier across the track is included)."""
    R, jump = np.diag([0.25, 0.0025]), np.array([0.3, 1.0])
    a = 0.9
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    plain = _robust_track(backend, robust, R, np.eye(2), jump)
    np.testing.assert_allclose(_robust_track(backend, robust, R, rot, jump), rot @ plain, atol=1e-6)
