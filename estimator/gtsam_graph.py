"""Graph building shared by the GTSAM fixed-lag backends (``isam2``, ``batch``).

Per state k: a Point2 key ``X(k)`` (position) and a 2-vector key ``V(k)`` (velocity). The first state
gets priors on both (position at the first measurement, zero velocity); every new state is linked to
the previous one by a ``WnoaMotionFactorPoint2`` in the same update (the incremental smoother is
fragile with keys that have no factor yet, and with prior-only variables). A measurement is a
``PriorFactorPoint2`` on ``X(k)`` (isotropic sigma, or a full 2x2 covariance), optionally wrapped in a
Huber / Cauchy robust loss.

Window: the smoothers marginalize keys whose timestamp is older than ``newest - lag``. We give each
key its state *index* k as timestamp (not its time in seconds) and ``lag = window - 1``, so exactly
``window`` states are kept whatever the Δt between measurements. The motion factors still use the
real times in seconds.

``gtsam`` is imported only when a core is constructed, so importing this module stays cheap.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

import numpy as np


def load_gtsam() -> ModuleType:
    """The ``gtsam`` module, imported on first use (a planner process must never load it)."""
    return importlib.import_module("gtsam")


def state_cov_from_joint(joint: Any, x_key: int, v_key: int) -> np.ndarray:
    """4x4 covariance in state order ``[px, py, vx, vy]`` from a GTSAM ``JointMarginal`` over (X, V).

    Read block by block with ``at``: ``fullMatrix()`` orders blocks by sorted key value, and the
    ``v`` symbols sort before the ``x`` symbols, which would silently swap position and velocity.
    """
    pp = np.asarray(joint.at(x_key, x_key))
    pv = np.asarray(joint.at(x_key, v_key))
    vv = np.asarray(joint.at(v_key, v_key))
    cov = np.block([[pp, pv], [pv.T, vv]])
    return 0.5 * (cov + cov.T)


class FixedLagCore:
    """Common update logic; subclasses build the smoother and extract the 4x4 covariance."""

    def __init__(
        self, *, q_c: float, window: int, init_pos_var: float, init_vel_var: float,
        robust: str | None = None, robust_k: float = 1.345,
    ) -> None:
        self._gtsam = load_gtsam()
        self._q_psd = np.array([q_c, q_c])
        self._window = window
        self._init_pos_sigma = float(np.sqrt(init_pos_var))
        self._init_vel_sigma = float(np.sqrt(init_vel_var))
        self._robust = robust
        self._robust_k = robust_k
        self._k = -1
        self._t = 0.0
        self._mean = np.zeros(4)
        self._smoother = self._make_smoother(float(window - 1))

    # -- hooks -------------------------------------------------------------------------------------
    def _make_smoother(self, lag: float) -> Any:
        raise NotImplementedError

    def _covariance(self, x_key: int, v_key: int) -> np.ndarray:
        raise NotImplementedError

    # -- keys and factors --------------------------------------------------------------------------
    def _keys(self, k: int) -> tuple[int, int]:
        g = self._gtsam
        return int(g.symbol("x", k)), int(g.symbol("v", k))

    def _measurement_factor(self, x_key: int, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None) -> Any:
        g = self._gtsam
        # A full covariance whitens by its Cholesky factor, so the robust loss below sees the Mahalanobis
        # residual and robust_k stays "in units of sigma" along every axis.
        if cov is None:
            noise = g.noiseModel.Isotropic.Sigma(2, sigma_m)
        else:
            # smart=False: the "smart" constructor turns a matrix with off-diagonals below 1e-9 into a
            # Diagonal model, silently dropping small correlations (1e-9 off the Kalman answer).
            noise = g.noiseModel.Gaussian.Covariance(np.asarray(cov, dtype=float), False)
        if self._robust == "huber":
            noise = g.noiseModel.Robust.Create(g.noiseModel.mEstimator.Huber.Create(self._robust_k), noise)
        elif self._robust == "cauchy":
            noise = g.noiseModel.Robust.Create(g.noiseModel.mEstimator.Cauchy.Create(self._robust_k), noise)
        return g.PriorFactorPoint2(x_key, np.asarray(xy, dtype=float), noise)

    # -- the three updates -------------------------------------------------------------------------
    def initialize(
        self, t_s: float, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """State 0: priors on X(0) and V(0), then the first measurement."""
        g = self._gtsam
        x0, v0 = self._keys(0)
        graph = g.NonlinearFactorGraph()
        graph.add(g.PriorFactorPoint2(x0, xy, g.noiseModel.Isotropic.Sigma(2, self._init_pos_sigma)))
        graph.add(g.PriorFactorVector(v0, np.zeros(2), g.noiseModel.Isotropic.Sigma(2, self._init_vel_sigma)))
        graph.add(self._measurement_factor(x0, xy, sigma_m, cov))
        values = g.Values()
        values.insert(x0, np.asarray(xy, dtype=float))
        values.insert(v0, np.zeros(2))
        return self._run(graph, values, {x0: 0.0, v0: 0.0}, 0, t_s)

    def add_state(
        self, t_s: float, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """State k+1 at ``t_s``, linked to state k by the WNOA factor, initialized at the prediction."""
        g = self._gtsam
        x_prev, v_prev = self._keys(self._k)
        k = self._k + 1
        x_new, v_new = self._keys(k)
        graph = g.NonlinearFactorGraph()
        graph.add(g.WnoaMotionFactorPoint2(
            g.StateData(x_prev, v_prev, self._t), g.StateData(x_new, v_new, t_s), self._q_psd,
        ))
        graph.add(self._measurement_factor(x_new, xy, sigma_m, cov))
        # The prediction is the natural linearization point; with a robust loss it is also what the
        # first reweighting sees, so an outlier is judged against the motion model, not against itself.
        dt = t_s - self._t
        values = g.Values()
        values.insert(x_new, self._mean[:2] + dt * self._mean[2:])
        values.insert(v_new, self._mean[2:].copy())
        return self._run(graph, values, {x_new: float(k), v_new: float(k)}, k, t_s)

    def add_measurement(
        self, xy: np.ndarray, sigma_m: float, cov: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One more measurement factor on the latest X(k); no new key."""
        g = self._gtsam
        x_key, _ = self._keys(self._k)
        graph = g.NonlinearFactorGraph()
        graph.add(self._measurement_factor(x_key, xy, sigma_m, cov))
        return self._run(graph, g.Values(), {}, self._k, self._t)

    def _run(
        self, graph: Any, values: Any, timestamps: dict[int, float], k: int, t_s: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        self._smoother.update(graph, values, timestamps)
        self._k, self._t = k, t_s
        x_key, v_key = self._keys(k)
        pos = np.asarray(self._smoother.calculateEstimatePoint2(x_key), dtype=float)
        vel = np.asarray(self._smoother.calculateEstimateVector(v_key), dtype=float)
        self._mean = np.concatenate([pos, vel])
        return self._mean.copy(), self._covariance(x_key, v_key)

    # -- diagnostics -------------------------------------------------------------------------------
    def graph_size(self) -> dict[str, int]:
        """``factor_slots`` (incl. empty ones), live ``factors`` and ``values`` held by the smoother."""
        factors = self._smoother.getFactors()
        return {
            "factor_slots": int(factors.size()),
            "factors": int(factors.nrFactors()),
            "values": int(self._smoother.calculateEstimate().size()),
        }
