"""Gaussian mixtures of 3-D voxel centres with a dedicated numpy EM and BIC model selection.

Why not scikit-learn: a BIC sweep with ``GaussianMixture`` costs seconds per set; this EM does the
same iterations (k-means++ / Lloyd initialisation, full covariances, ``reg_covar`` added to every
covariance, mean log-likelihood tolerance) several times faster. Details that matter:

* ``reg_covar`` defaults to the quantization variance voxel²/12: with a smaller floor components
  collapse onto single voxel planes and BIC swings between seeds.
* Log-responsibilities are clamped at ``-LOG_CLAMP`` before ``exp`` (tiny responsibilities do not
  matter, and ``exp`` of huge negative numbers is very slow).
* k is searched coarse-to-fine (a geometric grid, then bisection around the best), or, warm, starting
  from the previous plan's mixture; both end with a local refinement that merges / splits one
  component of the chosen mixture while that moves the choice. BIC differences below ``tie_tol`` are
  ties and go to the smaller k. Cold fits of a given k are seeded by ``(seed, k)``, so the answer
  does not depend on the order in which k values are tried.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LOG_CLAMP = 200.0
_LOG_2PI = float(np.log(2.0 * np.pi))
_LLOYD_ITERS = 10

#: Entries (flat 3x3 index) and factors of the quadratic features xx, yy, zz, xy, xz, yz.
_QUAD_IDX = np.array([0, 4, 8, 1, 2, 5])
_QUAD_FACTOR = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])

_NK_FLOOR = 10.0 * np.finfo(float).eps  # keeps an empty component's mean finite
_EYE3 = np.eye(3)[None]

#: Mixture parameters (weights (k,), means (k, 3), covariances (k, 3, 3)).
Params = tuple[np.ndarray, np.ndarray, np.ndarray]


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


def _features(X: np.ndarray) -> np.ndarray:
    """Quadratic features (n, 10) [xx, yy, zz, xy, xz, yz, x, y, z, 1]: with them every E-step is ONE
    matrix product (n, 10) @ (10, k) and every M-step one (k, n) @ (n, 10), instead of (k, n, 3)
    temporaries (~3x faster on the voxel sets here)."""
    x, y, z = X[:, 0], X[:, 1], X[:, 2]
    return np.stack([x * x, y * y, z * z, x * y, x * z, y * z, x, y, z, np.ones_like(x)], axis=1)


def _inv_logdet3(covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses (k, 3, 3) and log-determinants (k,) of symmetric positive definite 3x3 matrices, in
    closed form (cofactors): LAPACK's per-call overhead was a quarter of every E-step."""
    a, b, c = covs[:, 0, 0], covs[:, 0, 1], covs[:, 0, 2]
    d, e, f = covs[:, 1, 1], covs[:, 1, 2], covs[:, 2, 2]
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * c00 + b * c01 + c * c02
    inv = np.empty_like(covs)
    inv[:, 0, 0], inv[:, 0, 1], inv[:, 0, 2] = c00, c01, c02
    inv[:, 1, 1], inv[:, 1, 2], inv[:, 2, 2] = a * f - c * c, b * c - a * e, a * d - b * b
    inv[:, 1, 0], inv[:, 2, 0], inv[:, 2, 1] = c01, c02, inv[:, 1, 2]
    return inv / det[:, None, None], np.log(np.abs(det))  # reg_covar > 0 keeps det > 0


def _log_weighted(FT: np.ndarray, w: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """log(w_k N(x | mu_k, Sigma_k)) (k, n) from the transposed features FT (10, n) of the points.

    Component-major (k, n) layout: the reductions over components run along axis 0 of contiguous
    rows, which numpy vectorizes (reducing a short trailing axis is several times slower)."""
    P, log_det = _inv_logdet3(covs)
    Pm = np.matmul(P, means[:, :, None])[:, :, 0]
    # (10, k): the Mahalanobis distance as a linear function of the features
    coef = np.empty((10, means.shape[0]))
    coef[:6] = (P.reshape(-1, 9)[:, _QUAD_IDX] * _QUAD_FACTOR).T
    coef[6:9] = -2.0 * Pm.T
    coef[9] = (Pm * means).sum(axis=1)
    const = np.log(w) - 0.5 * (3 * _LOG_2PI + log_det)
    # const - 0.5 max(q, 0) as min(-0.5 q, 0) + const: the same bits (scaling by 0.5 is exact), one
    # whole-array pass fewer
    lp = (-0.5 * coef).T @ FT
    np.minimum(lp, 0.0, out=lp)  # in place: a (k, n) temporary is large enough to be a fresh mmap
    lp += const[:, None]
    return lp


def _e_step(
    FT: np.ndarray, w: np.ndarray, means: np.ndarray, covs: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted log-densities (k, n), per-point log-likelihood (n,) and responsibilities (k, n)
    (normalised from the same clamped exponentials, not a second exp pass)."""
    lp = _log_weighted(FT, w, means, covs)
    top = lp.max(axis=0)
    dens = lp - top[None, :]
    np.maximum(dens, -LOG_CLAMP, out=dens)  # in place, the same ufunc loops: the same bits
    np.exp(dens, out=dens)
    total = dens.sum(axis=0)
    dens /= total[None, :]
    return lp, top + np.log(total), dens


def _m_step(F: np.ndarray, resp: np.ndarray, reg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Parameters from responsibilities (k, n) and features F (n, 10)."""
    sums = resp @ F  # (k, 10): second moments, first moments, counts
    nk = sums[:, 9] + _NK_FLOOR
    means = sums[:, 6:9] / nk[:, None]
    m2 = sums[:, :6] / nk[:, None]
    covs = np.empty((resp.shape[0], 3, 3))
    for col, (a, b) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))):
        covs[:, a, b] = covs[:, b, a] = m2[:, col] - means[:, a] * means[:, b]
    covs += reg * _EYE3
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
    sq = (X * X).sum(axis=1)
    for _ in range(iters):
        d2 = 2.0 * X @ centers.T  # then sq - d2 + |c|^2, floored at 0, in place (the same bits)
        np.subtract(sq[:, None], d2, out=d2)
        d2 += (centers * centers).sum(axis=1)[None, :]
        np.maximum(d2, 0.0, out=d2)
        labels = d2.argmin(axis=1)
        counts = np.bincount(labels, minlength=centers.shape[0])
        for j in np.flatnonzero(counts == 0):
            far = int(d2[np.arange(X.shape[0]), labels].argmax())
            labels[far] = j
            d2[far] = 0.0
        sums = np.stack([np.bincount(labels, X[:, d], centers.shape[0]) for d in range(3)], axis=1)
        new = sums / np.bincount(labels, minlength=centers.shape[0])[:, None]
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
    init: Params | None = None,
    max_iter: int = 100,
    tol: float = 1e-3,
) -> Mixture:
    """EM for a k-component full-covariance mixture of points X (n, 3), n >= k.

    Cold: k-means++ (seeded by ``(seed, k)``) and a few Lloyd iterations give hard responsibilities
    for the first M-step. Warm: ``init`` = (weights (k,), means (k, 3), covs (k, 3, 3)) starts EM
    directly. Converged when the mean log-likelihood changes by less than ``tol``.
    """
    return _fit(_Prepared.of(X), k, reg_covar, seed, init, max_iter, tol)


@dataclass(frozen=True, eq=False)
class _Prepared:
    """Centred points and their features, computed once per point set (a BIC search fits it often)."""

    offset: np.ndarray
    Xc: np.ndarray
    F: np.ndarray
    FT: np.ndarray

    @staticmethod
    def of(X: np.ndarray) -> _Prepared:
        offset = X.mean(axis=0)  # centred features keep the moment sums well conditioned
        Xc = X - offset
        F = _features(Xc)
        return _Prepared(offset, Xc, F, np.ascontiguousarray(F.T))


def _fit(
    prep: _Prepared, k: int, reg_covar: float, seed: int, init: Params | None, max_iter: int, tol: float
) -> Mixture:
    offset, Xc, F, FT = prep.offset, prep.Xc, prep.F, prep.FT
    n = Xc.shape[0]
    if init is None:
        labels = _lloyd(Xc, _kmeanspp(Xc, k, np.random.default_rng([seed, k])), _LLOYD_ITERS)
        resp = np.zeros((k, n))
        resp[labels, np.arange(n)] = 1.0
        w, means, covs = _m_step(F, resp, reg_covar)
    else:
        w, means, covs = init[0], init[1] - offset, init[2]
    prev = -np.inf
    for _ in range(max_iter):
        lp, lse, resp = _e_step(FT, w, means, covs)
        w, means, covs = _m_step(F, resp, reg_covar)
        ll = float(lse.mean())
        if abs(ll - prev) < tol:
            break
        prev = ll
    lp, lse, _ = _e_step(FT, w, means, covs)
    total = float(lse.sum())
    bic = -2.0 * total + _n_params(k) * np.log(n)
    return Mixture(w, means + offset, covs, lp.argmax(axis=0), total, bic)


def assign(m: Mixture, X: np.ndarray) -> np.ndarray:
    """Most responsible component (n,) of each point X (n, 3) under mixture ``m``."""
    offset = X.mean(axis=0)
    FT = np.ascontiguousarray(_features(X - offset).T)
    return _log_weighted(FT, m.weights, m.means - offset, m.covs).argmax(axis=0)


def _choose(fits: dict[int, Mixture], tie_tol: float) -> int:
    best = min(m.bic for m in fits.values())
    return min(k for k, m in fits.items() if m.bic <= best + tie_tol)


def _split(m: Mixture) -> Params:
    """Parameters with k+1 components: the heaviest split in two along its principal axis (the halves
    of a uniform spread: means +-0.87 sigma, variance along the axis / 4)."""
    j = int(m.weights.argmax())
    lam, vec = np.linalg.eigh(m.covs[j])
    step = 0.87 * np.sqrt(lam[-1]) * vec[:, -1]
    cov = m.covs[j] - 0.75 * lam[-1] * np.outer(vec[:, -1], vec[:, -1])
    keep = np.arange(m.k) != j
    w = np.concatenate([m.weights[keep], [m.weights[j] / 2, m.weights[j] / 2]])
    means = np.vstack([m.means[keep], m.means[j] - step, m.means[j] + step])
    return w, means, np.concatenate([m.covs[keep], cov[None], cov[None]])


def _merge(m: Mixture) -> Params:
    """Parameters with k-1 components: the lightest merged into its nearest neighbour (moment matched)."""
    j = int(m.weights.argmin())
    d2 = ((m.means - m.means[j]) ** 2).sum(axis=1)
    d2[j] = np.inf
    i = int(d2.argmin())
    wi, wj = m.weights[i], m.weights[j]
    w = wi + wj
    mu = (wi * m.means[i] + wj * m.means[j]) / w
    second = wi * (m.covs[i] + np.outer(m.means[i], m.means[i])) + wj * (
        m.covs[j] + np.outer(m.means[j], m.means[j])
    )
    weights, means, covs = m.weights.copy(), m.means.copy(), m.covs.copy()
    weights[i], means[i], covs[i] = w, mu, second / w - np.outer(mu, mu)
    keep = np.arange(m.k) != j
    return weights[keep], means[keep], covs[keep]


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
    prep = _Prepared.of(X)

    def fit(k: int, init: Params | None = None) -> None:  # keeps the better fit of each k
        if lo <= k <= hi and (init is not None or k not in fits):
            m = _fit(prep, k, reg_covar, seed, init, max_iter, tol)
            if k not in fits or m.bic < fits[k].bic:
                fits[k] = m

    if warm is not None and lo <= warm.k <= hi:
        fit(warm.k, (warm.weights, warm.means, warm.covs))
    else:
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
                break
            for j in todo:
                fit(j)
    # Local refinement: merge / split one component of the chosen mixture and rerun EM from there.
    # This escapes the local optima of a single k-means initialisation (two blobs under one
    # component, one blob under two) and is the whole search when warm-started.
    tried: set[int] = set()
    while True:
        k = _choose(fits, tie_tol)
        if k in tried:
            return fits[k]
        tried.add(k)
        if k > 1:
            fit(k - 1, _merge(fits[k]))
        fit(k + 1, _split(fits[k]))
