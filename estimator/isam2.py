"""``isam2`` backend (default): ``gtsam.IncrementalFixedLagSmoother`` over the WNOA factor graph.

``findUnusedFactorSlots = True`` makes ISAM2 reuse the slots of marginalized factors; without it the
factor graph grows by ~3 slots per step forever and the update time with it (measured: 9,000 slots
after 3,000 steps, update time doubled). The 4x4
covariance with the position-velocity cross terms comes from ``getISAM2().jointMarginalCovariance``
(``marginalCovariance`` only gives one key's 2x2), the 9x9 of pose tracking likewise. Factorization is
QR (see ``_make_smoother``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from estimator.gtsam_graph import FixedLagCore, cov_from_joint, state_cov_from_joint


class Isam2Core(FixedLagCore):
    """Incremental fixed-lag smoother keeping ``window`` states."""

    def _make_smoother(self, lag: float) -> Any:
        g = self._gtsam
        params = g.ISAM2Params()
        params.findUnusedFactorSlots = True
        # QR instead of the default Cholesky: Cholesky squares the condition number, and at short Δt with
        # a small sigma the velocity then drifts ~1e-9 from the exact answer; QR stays at ~1e-13 for ~10%
        # more time per update.
        params.setFactorization("QR")
        return g.IncrementalFixedLagSmoother(lag, params)

    def _covariance(self, x_key: int, v_key: int) -> np.ndarray:
        joint = self._smoother.getISAM2().jointMarginalCovariance([x_key, v_key])
        return state_cov_from_joint(joint, x_key, v_key)

    def _covariance_full(self, keys: list[int]) -> np.ndarray:
        return cov_from_joint(self._smoother.getISAM2().jointMarginalCovariance(keys), keys)

    def _exact_estimate(self) -> Any:
        # ISAM2 back-substitutes only where the solution changed by more than its wildfire threshold
        # (1e-3): with pose tracking a fix at the latest time moves the heading and anchor by less than
        # that, and calculateEstimate() would return them stale (~6e-4 off). The full back-substitution
        # is exact. (The 4-state path keeps calculateEstimate(), bit-identical to before.)
        return self._smoother.getISAM2().calculateBestEstimate()
