"""``batch`` backend: ``gtsam.BatchFixedLagSmoother`` (Levenberg-Marquardt over the whole window).

Re-solves the window every update: slower than ``isam2`` but with no incremental state to go stale,
and a robust loss is iterated to convergence. The Python wrapper has no ``marginalCovariance``; the
4x4 covariance comes from a QR of the window's linearized factors (see ``_covariance``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from estimator.gtsam_graph import FixedLagCore


def _inv_upper_2x2(U: np.ndarray) -> np.ndarray:
    a, b, c = U[0, 0], U[0, 1], U[1, 1]
    return np.array([[1.0 / a, -b / (a * c)], [0.0, 1.0 / c]])


def _inv_upper_4x4(R: np.ndarray) -> np.ndarray:
    """Inverse of an upper-triangular (4, 4) matrix by 2x2 blocks.

    In closed form rather than LAPACK: scipy's threaded triangular solve stalls for milliseconds (p99.9
    8 ms for a 4x4) when other processes keep the cores busy.
    """
    A_inv, C_inv = _inv_upper_2x2(R[:2, :2]), _inv_upper_2x2(R[2:, 2:])
    out = np.zeros((4, 4))
    out[:2, :2], out[2:, 2:] = A_inv, C_inv
    out[:2, 2:] = -A_inv @ R[:2, 2:] @ C_inv
    return out


def inv_upper(R: np.ndarray) -> np.ndarray:
    """Inverse of an upper-triangular (n, n) matrix by back substitution (no LAPACK, see above)."""
    n = R.shape[0]
    out = np.zeros((n, n))
    for i in range(n - 1, -1, -1):
        out[i, i] = 1.0 / R[i, i]
        if i + 1 < n:
            out[i, i + 1:] = -(R[i, i + 1:] @ out[i + 1:, i + 1:]) / R[i, i]
    return out


class BatchCore(FixedLagCore):
    """Batch fixed-lag smoother keeping ``window`` states."""

    def _make_smoother(self, lag: float) -> Any:
        g = self._gtsam
        params = g.LevenbergMarquardtParams()
        # QR, not Cholesky: Cholesky squares the condition number, which at short Δt / small sigma costs
        # ~1e-9 in the velocity; QR keeps the batch solution at ~1e-14 of the Kalman filter.
        params.setLinearSolverType("MULTIFRONTAL_QR")
        if self._robust is None:
            # Without a robust loss the problem is linear: one Gauss-Newton step from any point is the
            # exact solution. The default damping (1e-5) would bias that step by ~1e-9 and extra
            # iterations only re-solve the optimum; a tiny (not zero: LM multiplies it on a rejected
            # step) damping and a single iteration are exact and fast.
            params.setlambdaInitial(1e-14)
            params.setMaxIterations(1)
        return g.BatchFixedLagSmoother(lag, params)

    def _covariance(self, x_key: int, v_key: int) -> np.ndarray:
        # gtsam.Marginals (Cholesky only in Python) fails as "indeterminate" for Δt below ~10 ms, where
        # the WNOA information is ~1/Δt³. Instead: eliminate the window with QR, latest state last. The
        # last two conditionals p(X | V) p(V) form the upper-triangular square-root information R_ll of
        # the latest state, and cov = R_ll⁻¹ R_ll⁻ᵀ without squaring the condition number. (GTSAM's
        # Eigen QR, not numpy's: a threaded BLAS on a 60x40 matrix stalls when the cores are busy.)
        g = self._gtsam
        estimate = self._smoother.calculateEstimate()
        ordering = g.Ordering()
        for key in estimate.keys():
            if key not in (x_key, v_key):
                ordering.push_back(key)
        ordering.push_back(x_key)
        ordering.push_back(v_key)
        linear = self._smoother.getFactors().linearize(estimate)
        bayes_net = linear.eliminateSequential(ordering, g.EliminateQR)
        p_x_given_v, p_v = bayes_net.at(bayes_net.size() - 2), bayes_net.at(bayes_net.size() - 1)
        R_ll = np.zeros((4, 4))
        R_ll[:2, :2] = p_x_given_v.R()
        S = np.asarray(p_x_given_v.S())
        if S.size:  # empty for the first state: its X and V are not linked by any factor yet
            R_ll[:2, 2:] = S
        R_ll[2:, 2:] = p_v.R()
        R_inv = _inv_upper_4x4(R_ll)
        cov = R_inv @ R_inv.T
        return 0.5 * (cov + cov.T)

    def _covariance_full(self, keys: list[int]) -> np.ndarray:
        # As ``_covariance``, for any set of latest-state keys: eliminate them last (in ``keys`` order),
        # assemble their square-root information R from the last conditionals, cov = R^-1 R^-T.
        g = self._gtsam
        estimate = self._smoother.calculateEstimate()
        ordering = g.Ordering()
        for key in estimate.keys():
            if key not in keys:
                ordering.push_back(key)
        for key in keys:
            ordering.push_back(key)
        linear = self._smoother.getFactors().linearize(estimate)
        bayes_net = linear.eliminateSequential(ordering, g.EliminateQR)
        # by frontal key, not by position: a disconnected key (the yaw rate right after the first pose)
        # is its own elimination tree, and GTSAM emits the trees' conditionals in any order
        by_frontal = {int(c.keys()[0]): c for c in (bayes_net.at(i) for i in range(bayes_net.size()))}
        conditionals = [by_frontal[key] for key in keys]
        dims = [int(c.R().shape[0]) for c in conditionals]
        offsets = dict(zip(keys, np.cumsum([0, *dims[:-1]]).tolist(), strict=True))
        n = int(sum(dims))
        R = np.zeros((n, n))
        for key, c, d in zip(keys, conditionals, dims, strict=True):
            o = offsets[key]
            R[o:o + d, o:o + d] = c.R()
            S = np.asarray(c.S())
            col = 0
            for parent in list(c.keys())[1:]:
                pd = dims[keys.index(int(parent))]
                po = offsets[int(parent)]
                R[o:o + d, po:po + pd] = S[:, col:col + pd]
                col += pd
        R_inv = inv_upper(R)
        cov = R_inv @ R_inv.T
        return 0.5 * (cov + cov.T)
