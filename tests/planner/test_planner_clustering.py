"""Numpy EM + BIC model selection, and minimum-volume enclosing ellipsoids."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.mixture import GaussianMixture

from planner.clustering import assign, fit_gmm, select_gmm
from planner.ellipsoids import Ellipsoids, cluster_ellipsoids, mvee_batch, thicken

RES = 0.03
REG = RES**2 / 12


def _blobs(rng: np.random.Generator, k: int, n_each: int = 150) -> np.ndarray:
    """k voxelized Gaussian blobs (sigma 4 cm) at least 0.35 m apart."""
    centers: list[np.ndarray] = []
    while len(centers) < k:
        c = rng.uniform(-0.8, 0.8, 3)
        if all(np.linalg.norm(c - o) > 0.35 for o in centers):
            centers.append(c)
    X = np.concatenate([c + 0.04 * rng.standard_normal((n_each, 3)) for c in centers])
    return np.unique(np.round(X / RES) * RES, axis=0)


@pytest.mark.parametrize("k_true", [1, 3, 5, 8])
def test_bic_picks_the_true_number_of_well_separated_blobs(k_true: int) -> None:
    X = _blobs(np.random.default_rng(k_true), k_true)
    assert select_gmm(X, 1, 12, REG).k == k_true


def test_warm_start_keeps_the_true_k_and_a_comparable_bic() -> None:
    X = _blobs(np.random.default_rng(7), 5)
    cold = select_gmm(X, 1, 12, REG)
    X2 = np.concatenate([X, X[:20] + RES])  # the map grew a little
    warm = select_gmm(X2, 1, 12, REG, warm=cold)
    fresh = select_gmm(X2, 1, 12, REG)
    assert warm.k == fresh.k == 5
    assert warm.bic == pytest.approx(fresh.bic, abs=20.0)


def test_em_matches_scikit_learn_from_the_same_start() -> None:
    X = _blobs(np.random.default_rng(3), 4)
    ours = fit_gmm(X, 4, REG, seed=0, tol=1e-10, max_iter=500)
    sk = GaussianMixture(4, reg_covar=REG, means_init=ours.means, tol=1e-10, max_iter=500).fit(X)
    assert ours.bic == pytest.approx(sk.bic(X), rel=1e-9)
    np.testing.assert_allclose(np.sort(ours.weights), np.sort(sk.weights_), atol=1e-8)


def test_clustering_is_deterministic_for_a_seed_and_depends_on_it_only_through_k_means() -> None:
    X = _blobs(np.random.default_rng(11), 6)
    a, b = select_gmm(X, 1, 12, REG, seed=4), select_gmm(X, 1, 12, REG, seed=4)
    assert a.k == b.k
    np.testing.assert_array_equal(a.means, b.means)
    np.testing.assert_array_equal(a.labels, b.labels)


def test_assign_gives_the_fitted_labels_on_the_fitted_points() -> None:
    X = _blobs(np.random.default_rng(5), 3)
    m = fit_gmm(X, 3, REG)
    np.testing.assert_array_equal(assign(m, X), m.labels)


def test_k_is_capped_by_the_number_of_points() -> None:
    X = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])
    assert select_gmm(X, 1, 20, REG).k <= 2


def _cov_ellipsoid_volume(points: np.ndarray) -> float:
    """Volume of the covariance-shaped ellipsoid around the mean scaled to enclose every point."""
    mu = points.mean(axis=0)
    P = np.linalg.inv(np.cov(points.T))
    r2 = np.einsum("pi,ij,pj->p", points - mu, P, points - mu).max()
    return float(4 / 3 * np.pi / np.sqrt(np.linalg.det(P / r2)))


@given(seed=st.integers(0, 10_000), n=st.integers(8, 200))
@settings(max_examples=25, deadline=None)
def test_mvee_contains_its_points_and_beats_the_covariance_ellipsoid(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.standard_normal((n, 3)) @ rng.normal(size=(3, 3)) * 0.1
    (center,), (A,) = mvee_batch([pts], tol=1e-3)
    r2 = np.einsum("pi,ij,pj->p", pts - center, A, pts - center)
    assert r2.max() <= 1.0 + 1e-9
    volume = 4 / 3 * np.pi / np.sqrt(np.linalg.det(A))
    assert volume <= _cov_ellipsoid_volume(pts) * (1 + 1e-9)


def test_mvee_of_a_cube_is_its_circumscribed_sphere() -> None:
    cube = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T.astype(float)
    (center,), (A,) = mvee_batch([cube], tol=1e-6)
    np.testing.assert_allclose(center, 0.0, atol=1e-6)
    np.testing.assert_allclose(A, np.eye(3) / 3.0, atol=1e-5)


def test_flat_clusters_are_thickened_to_at_least_one_voxel() -> None:
    g = np.mgrid[0:6, 0:4].reshape(2, -1).T * RES
    plane = np.column_stack([g, np.full(len(g), 0.5)])  # one voxel plane
    single = np.array([[0.3, 0.3, 0.3]])
    assert thicken(plane, RES).shape[0] == 2 * plane.shape[0]
    ell = cluster_ellipsoids(np.vstack([plane, single]), np.array([0] * len(plane) + [1]), RES)
    semi = 1.0 / np.sqrt(np.linalg.eigvalsh(ell.shape))
    assert ell.count == 2 and np.all(np.isfinite(semi))
    assert semi.min() >= RES / 2 - 1e-12
    for e, pts in ((0, plane), (1, single)):
        d = pts - ell.centers[e]
        assert np.einsum("pi,ij,pj->p", d, ell.shape[e], d).max() <= 1.0 + 1e-9


def test_no_points_give_no_ellipsoids() -> None:
    ell = cluster_ellipsoids(np.zeros((0, 3)), np.zeros(0, dtype=int), RES)
    assert ell.count == 0
    assert Ellipsoids.empty().count == 0


def test_dropping_interior_voxels_keeps_every_hull_vertex() -> None:
    from scipy.spatial import ConvexHull

    from planner.ellipsoids import interior_voxels

    rng = np.random.default_rng(0)
    X = _blobs(rng, 3, n_each=400) + RES / 2  # map voxel centres sit at half-voxel offsets
    X = np.vstack([X, X[:5] + 0.004])  # and a few off-grid points, which must never be dropped
    labels = fit_gmm(X, 3, REG).labels
    inner = interior_voxels(X, labels, RES)
    assert 0.2 < inner.mean() < 0.9  # a real reduction, but not everything
    for j in range(3):
        pts = X[labels == j]
        hull = {tuple(p) for p in pts[ConvexHull(pts).vertices]}
        kept = {tuple(p) for p in X[(labels == j) & ~inner]}
        assert hull <= kept
    assert not inner[-5:].any()


def test_the_map_proxy_encloses_every_voxel_of_each_set_in_its_own_ellipsoids() -> None:
    from planner_helpers import shell_sets

    from planner.config import PlannerConfig
    from planner.proxy import EllipsoidProxy

    sets = shell_sets()
    # sub-sampled fit, all assigned
    fit = EllipsoidProxy.from_config(PlannerConfig(max_cluster_points=300)).fit(sets)
    for ell, pts, labels in (
        (fit.frontier, sets.frontier, fit.labels_frontier),
        (fit.occupied, sets.occupied, fit.labels_occupied),
    ):
        assert labels is not None and ell.count == np.unique(labels).size
        for e, j in enumerate(np.unique(labels)):
            d = pts[labels == j] - ell.centers[e]
            assert np.einsum("pi,ij,pj->p", d, ell.shape[e], d).max() <= 1.0 + 1e-9


def test_the_covariance_fallback_encloses_its_points() -> None:
    from planner.ellipsoids import covariance_ellipsoids

    rng = np.random.default_rng(3)
    sets = [rng.standard_normal((n, 3)) * 0.05 for n in (1, 5, 40)]
    centers, A = covariance_ellipsoids(sets, RES)
    for c, s in enumerate(sets):
        d = s - centers[c]
        assert np.einsum("pi,ij,pj->p", d, A[c], d).max() <= 1.0 + 1e-9
        assert np.all(np.linalg.eigvalsh(A[c]) > 0)
