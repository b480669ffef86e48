"""Gaussian mixtures of 3-D voxel centres with a dedicated numpy EM and BIC model selection.

Why not scikit-learn: a BIC sweep with ``GaussianMixture`` costs seconds per set (pitfalls.md); this EM
does the same iterations (k-means++ / Lloyd initialisation, full covariances, ``reg_covar`` added to
every covariance, mean log-likelihood tolerance) several times faster. Details that matter:

* ``reg_covar`` defaults to the quantization variance voxel²/12: with a smaller floor components
  collapse onto single voxel planes and BIC swings between seeds.
* Log-responsibilities are clamped at ``-LOG_CLAMP`` before ``exp`` (tiny responsibilities do not
  matter, and ``exp`` of huge negative numbers is very slow).
* k is searched coarse-to-fine (a geometric grid, then bisection around the best), or, warm, from the
  previous plan's mixture by merging / splitting one component while BIC improves. BIC differences
  below ``tie_tol`` are ties and go to the smaller k. Every fit of a given k is seeded by ``(seed, k)``,
  so the answer does not depend on the order in which k values are tried.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LOG_CLAMP = 200.0
_LOG_2PI = float(np.log(2.0 * np.pi))
_LLOYD_ITERS = 10


@dataclass(frozen=True, eq=False)
class Mixture:
    """A fitted mixture: ``weights`` (k,), ``means`` (k, 3), ``covs`` (k, 3, 3); ``labels`` (n,) of the
    fitted points (argmax responsibility); ``log_likelihood`` total over the n points; ``bic``."""

    weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray
    labels: np.ndarray
    log_likelihood: float
    bic: float

    @property
    def k(self) -> int:
        return int(self.weights.shape[0])


def _n_params(k: int, d: int = 3) -> int:
    return k * d + k * d * (d + 1) // 2 + (k - 1)


def _log_gauss(X: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """log N(x | mu_k, Sigma_k) for X (n, 3) -> (n, k)."""
    L = np.linalg.cholesky(covs)
    Linv = np.linalg.inv(L)
    y = np.matmul(X[None, :, :], np.swapaxes(Linv, 1, 2)) - np.einsum("kij,kj->ki", Linv, means)[:, None, :]
    maha = np.einsum("kni,kni->kn", y, y)
    log_det = np.log(np.diagonal(L, axis1=1, axis2=2)).sum(axis=1)
    return (-0.5 * (3 * _LOG_2PI + maha) - log_det[:, None]).T


def _e_step(
    X: np.ndarray, w: np.ndarray, means: np.ndarray, covs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted log-densities (n, k) and per-point log-likelihood (n,)."""
    lp = _log_gauss(X, means, covs) + np.log(w)[None, :]
    top = lp.max(axis=1)
    lse = top + np.log(np.exp(np.maximum(lp - top[:, None], -LOG_CLAMP)).sum(axis=1))
    return lp, lse


def _m_step(X: np.ndarray, resp: np.ndarray, reg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    nk = resp.sum(axis=0) + 10.0 * np.finfo(float).eps
    means = (resp.T @ X) / nk[:, None]
    diff = X[None, :, :] - means[:, None, :]
    covs = np.einsum("nk,kni,knj->kij", resp, diff, diff) / nk[:, None, None]
    covs += reg * np.eye(3)[None]
    return nk / nk.sum(), means, covs


def _kmeanspp(X: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    n = X.shape[0]
    centers = np.empty((k, 3))
    centers[0] = X[rng.integers(n)]
    d2 = ((X - centers[0]) ** 2).sum(axis=1)
    for j in range(1, k):
        total = d2.sum()
        idx = (
            int(rng.integers(n)) if total <= 0 else int(np.searchsorted(np.cumsum(d2), rng.random() * total))
        )
        centers[j] = X[min(idx, n - 1)]
        d2 = np.minimum(d2, ((X - centers[j]) ** 2).sum(axis=1))
    return centers


def _lloyd(X: np.ndarray, centers: np.ndarray, iters: int) -> np.ndarray:
    """A few k-means iterations; returns hard labels (n,). Empty clusters take the farthest point."""
    centers = centers.copy()
    labels = np.zeros(X.shape[0], dtype=int)
    for _ in range(iters):
        d2 = ((X[:, None, :] - centers[None, :, :]) ** 2).sum(axis=2)
        labels = d2.argmin(axis=1)
        counts = np.bincount(labels, minlength=centers.shape[0])
        for j in np.flatnonzero(counts == 0):
            far = int(d2[np.arange(X.shape[0]), labels].argmax())
            labels[far] = j
            d2[far] = 0.0
        new = np.zeros_like(centers)
        np.add.at(new, labels, X)
        new /= np.bincount(labels, minlength=centers.shape[0])[:, None]
        if np.array_equal(new, centers):
            break
        centers = new
    return labels


def fit_gmm(
    X: np.ndarray,
    k: int,
    reg_covar: float,
    *,
    seed: int = 0,
    init_means: np.ndarray | None = None,
    max_iter: int = 100,
    tol: float = 1e-3,
) -> Mixture:
    """EM for a k-component full-covariance mixture of points X (n, 3), n >= k.

    Initialised from k-means++ (seeded by ``(seed, k)``) or from ``init_means`` (k, 3), then a few
    Lloyd iterations give hard responsibilities for the first M-step. Converged when the mean
    log-likelihood changes by less than ``tol``.
    """
    n = X.shape[0]
    if init_means is None:
        init_means = _kmeanspp(X, k, np.random.default_rng([seed, k]))
    labels = _lloyd(X, np.asarray(init_means, dtype=float), _LLOYD_ITERS)
    resp = np.zeros((n, k))
    resp[np.arange(n), labels] = 1.0
    w, means, covs = _m_step(X, resp, reg_covar)
    prev = -np.inf
    for _ in range(max_iter):
        lp, lse = _e_step(X, w, means, covs)
        resp = np.exp(np.maximum(lp - lse[:, None], -LOG_CLAMP))
        w, means, covs = _m_step(X, resp, reg_covar)
        ll = float(lse.mean())
        if abs(ll - prev) < tol:
            break
        prev = ll
    lp, lse = _e_step(X, w, means, covs)
    total = float(lse.sum())
    return Mixture(w, means, covs, lp.argmax(axis=1), total, -2.0 * total + _n_params(k) * np.log(n))


def _choose(fits: dict[int, Mixture], tie_tol: float) -> int:
    best = min(m.bic for m in fits.values())
    return min(k for k, m in fits.items() if m.bic <= best + tie_tol)


def _split(m: Mixture) -> np.ndarray:
    """Means (k+1, 3): the heaviest component split in two along its principal axis."""
    j = int(m.weights.argmax())
    lam, vec = np.linalg.eigh(m.covs[j])
    step = np.sqrt(lam[-1]) * vec[:, -1]
    return np.vstack([np.delete(m.means, j, axis=0), m.means[j] - step, m.means[j] + step])


def _merge(m: Mixture) -> np.ndarray:
    """Means (k-1, 3): the lightest component dropped (its points go to their nearest neighbours)."""
    return np.delete(m.means, int(m.weights.argmin()), axis=0)


def select_gmm(
    X: np.ndarray,
    k_min: int,
    k_max: int,
    reg_covar: float,
    *,
    seed: int = 0,
    warm: Mixture | None = None,
    tie_tol: float = 20.0,
    max_iter: int = 100,
    tol: float = 1e-3,
) -> Mixture:
    """The BIC-best mixture of X (n, 3) with k in [k_min, min(k_max, n)]; ties go to the smaller k."""
    n = X.shape[0]
    hi = max(1, min(k_max, n))
    lo = min(k_min, hi)
    fits: dict[int, Mixture] = {}

    def fit(k: int, init: np.ndarray | None = None) -> None:
        if k not in fits and lo <= k <= hi:
            fits[k] = fit_gmm(X, k, reg_covar, seed=seed, init_means=init, max_iter=max_iter, tol=tol)

    if warm is not None and lo <= warm.k <= hi:
        fit(warm.k, warm.means)
        if warm.k > 1:
            fit(warm.k - 1, _merge(warm))
        fit(warm.k + 1, _split(warm))
        while True:  # keep merging / splitting while the chosen k sits at the edge of what was tried
            k = _choose(fits, tie_tol)
            if k == min(fits) and k - 1 >= lo and k - 1 not in fits:
                fit(k - 1, _merge(fits[k]))
            elif k == max(fits) and k + 1 <= hi and k + 1 not in fits:
                fit(k + 1, _split(fits[k]))
            else:
                return fits[k]
    for k in sorted({round(v) for v in np.geomspace(lo, hi, num=min(5, hi - lo + 1))}):
        fit(k)
    while True:  # bisection around the current choice until both neighbours are known
        k = _choose(fits, tie_tol)
        below = [j for j in fits if j < k]
        above = [j for j in fits if j > k]
        todo = []
        if below and k - max(below) > 1:
            todo.append((max(below) + k) // 2)
        if above and min(above) - k > 1:
            todo.append((k + min(above)) // 2)
        if not todo:
            return fits[k]
        for j in todo:
            fit(j)
