"""The per-cluster ellipsoid cache of the proxy: a cluster whose points did not change gets back the
bits a refit gives, a changed one is refitted, and the cache keeps only the last call's clusters."""

from __future__ import annotations

import numpy as np

from planner.ellipsoids import EllipsoidCache, cluster_ellipsoids


def _clusters(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Four blobs of voxel centres on a 3 cm grid (one flat), labelled by blob."""
    rng = np.random.default_rng(seed)
    parts, labels = [], []
    for j, (c, spread) in enumerate(((0.0, 4), (0.3, 3), (0.6, 5), (0.9, 0))):
        ijk = rng.integers(-4, 5, size=(150, 3)) * np.array([1, 1, 1 if spread else 0])
        pts = np.unique(ijk, axis=0) * 0.03 + np.array([c, 0.1 * j, 0.4])
        parts.append(pts)
        labels.append(np.full(len(pts), j))
    return np.concatenate(parts), np.concatenate(labels)


def _same(a, b) -> bool:  # type: ignore[no-untyped-def]
    return all(np.array_equal(getattr(a, n), getattr(b, n)) for n in ("centers", "shape", "dual"))


def test_unchanged_clusters_come_back_bit_identical_and_changed_ones_are_refitted() -> None:
    points, labels = _clusters(0)
    cache = EllipsoidCache()
    first = cluster_ellipsoids(points, labels, 0.03, 1e-2, cache)
    assert _same(first, cluster_ellipsoids(points, labels, 0.03, 1e-2))
    assert (cache.hits, cache.misses) == (0, 4)
    # drop an outer point of cluster 2 only: three clusters hit, one is refitted
    idx2 = np.flatnonzero(labels == 2)
    drop = idx2[np.argmax(points[idx2, 0])]
    keep = np.arange(len(points)) != drop
    second = cluster_ellipsoids(points[keep], labels[keep], 0.03, 1e-2, cache)
    assert (cache.hits, cache.misses) == (3, 5)
    assert _same(second, cluster_ellipsoids(points[keep], labels[keep], 0.03, 1e-2))
    assert not np.array_equal(second.shape[2], first.shape[2])
    # only the last call is kept: the original set refits cluster 2 again
    cluster_ellipsoids(points, labels, 0.03, 1e-2, cache)
    assert (cache.hits, cache.misses) == (6, 6)
