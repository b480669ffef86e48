"""``batch`` backend: ``gtsam.BatchFixedLagSmoother`` (Levenberg-Marquardt over the whole window).

Re-solves the window every update: slower than ``isam2`` but with no incremental state to go stale,
and a robust loss is iterated to convergence. The Python wrapper has no ``marginalCovariance``, so
the 4x4 covariance comes from ``gtsam.Marginals`` over the smoother's factors at its estimate.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from estimator.gtsam_graph import FixedLagCore, state_cov_from_joint


class BatchCore(FixedLagCore):
    """Batch fixed-lag smoother keeping ``window`` states."""

    def _make_smoother(self, lag: float) -> Any:
        g = self._gtsam
        return g.BatchFixedLagSmoother(lag, g.LevenbergMarquardtParams())

    def _covariance(self, x_key: int, v_key: int) -> np.ndarray:
        g = self._gtsam
        marginals = g.Marginals(self._smoother.getFactors(), self._smoother.calculateEstimate())
        return state_cov_from_joint(marginals.jointMarginalCovariance([x_key, v_key]), x_key, v_key)
