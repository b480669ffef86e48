"""GTSAM factors of the pose-tracking states (all linear, so the graph stays exactly Gaussian).

Per augmented state k, besides ``X(k)`` (Point2) and ``V(k)`` (2-vector): ``T(k)`` heading and
``W(k)`` yaw rate (1-vectors, the native 1-D ``WnoaMotionFactorPoint1`` links them), ``B(k)`` the
anchor (3-vector, a ``BetweenFactorVector`` random walk; with ``anchor_turns`` a linear factor
``B(k) = Phi_b B(k-1) + w`` whose ``Phi_b`` turns the translation by the predicted yaw rate,
``anchor_factor``). The pose measurement
``z = [px + bx, py + by, theta + btheta]`` is a linear factor on ``(X, T, B)`` with its constant
closed-form Jacobians (``pose_factor``). The lateral-velocity factor (``lateral_factor``) is linear
too, on ``(V, T)``, its Jacobians fixed at the state's prediction (``estimator.pose_model.lateral_row``).
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np

from estimator.pose_model import (
    THETA,
    PoseParams,
    anchor_process_noise,
    anchor_rate,
    anchor_transition,
    lateral_row,
)

_H_X = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
_H_T = np.array([[0.0], [0.0], [1.0]])
_H_B = np.eye(3)


def pose_keys(g: ModuleType, k: int) -> tuple[int, int, int]:
    """``(T(k), W(k), B(k))``."""
    return int(g.symbol("t", k)), int(g.symbol("w", k)), int(g.symbol("b", k))


def _inv_lower_3x3(L: np.ndarray) -> np.ndarray:
    """Inverse of a lower-triangular (3, 3) matrix in closed form (no threaded LAPACK call)."""
    a, d, f = L[0, 0], L[1, 1], L[2, 2]
    b, c, e = L[1, 0], L[2, 0], L[2, 1]
    return np.array([
        [1.0 / a, 0.0, 0.0],
        [-b / (a * d), 1.0 / d, 0.0],
        [(b * e - c * d) / (a * d * f), -e / (d * f), 1.0 / f],
    ])


def pose_factor(g: ModuleType, x_key: int, t_key: int, b_key: int, z: np.ndarray, cov: np.ndarray) -> Any:
    """The linear factor ``[px + bx, py + by, theta + btheta] = z`` with covariance ``cov`` (3, 3).

    The model is linear, so the factor is GTSAM's own ``JacobianFactor`` (whitened by the Cholesky
    factor of ``cov``: ``L^-1 H x = L^-1 z`` with unit noise) inside a ``LinearContainerFactor`` whose
    linearization point is zero, i.e. the factor is stated in absolute coordinates: exact at any
    linearization point, and no Python callback per linearization (a ``CustomFactor`` cost ~4x the
    update time).
    """
    W = _inv_lower_3x3(np.linalg.cholesky(np.asarray(cov, dtype=float)))
    zero = g.Values()
    zero.insert(x_key, np.zeros(2))
    zero.insert(t_key, np.zeros(1))
    zero.insert(b_key, np.zeros(3))
    linear = g.JacobianFactor(
        x_key, W @ _H_X, t_key, W @ _H_T, b_key, W @ _H_B, W @ np.asarray(z, dtype=float),
        g.noiseModel.Unit.Create(3),
    )
    return g.LinearContainerFactor(linear, zero)


def lateral_factor(
    g: ModuleType, v_key: int, t_key: int, theta0: float, v0: np.ndarray, sigma_mps: float
) -> Any:
    """The lateral-velocity factor ``n0 . v - s0 theta = -s0 theta0`` linearized at ``(theta0, v0)``,
    whitened by ``1 / sigma_mps``, as a ``JacobianFactor`` in absolute coordinates (like ``pose_factor``)."""
    row, rhs = lateral_row(theta0, v0)
    w = 1.0 / sigma_mps
    zero = g.Values()
    zero.insert(v_key, np.zeros(2))
    zero.insert(t_key, np.zeros(1))
    linear = g.JacobianFactor(
        v_key, w * row[2:4].reshape(1, 2), t_key, w * row[THETA:THETA + 1].reshape(1, 1),
        np.array([w * rhs]), g.noiseModel.Unit.Create(1),
    )
    return g.LinearContainerFactor(linear, zero)


def anchor_factor(g: ModuleType, bp_key: int, bn_key: int, phi: np.ndarray, var: np.ndarray) -> Any:
    """The linear anchor transition ``B(n) - phi B(p) = w``, ``w ~ N(0, diag(var))``, whitened, as a
    ``JacobianFactor`` in absolute coordinates (like ``pose_factor``)."""
    W = np.diag(1.0 / np.sqrt(var))
    zero = g.Values()
    zero.insert(bp_key, np.zeros(3))
    zero.insert(bn_key, np.zeros(3))
    linear = g.JacobianFactor(bp_key, -W @ phi, bn_key, W, np.zeros(3), g.noiseModel.Unit.Create(3))
    return g.LinearContainerFactor(linear, zero)


def augmentation(
    g: ModuleType, k: int, heading_rad: float, params: PoseParams
) -> tuple[Any, Any, dict[int, float]]:
    """Priors, initial values and timestamps of the pose keys of state ``k`` (pose tracking starts)."""
    t_key, w_key, b_key = pose_keys(g, k)
    mean, cov = params.prior(heading_rad)
    sig = np.sqrt(np.diag(cov))
    graph = g.NonlinearFactorGraph()
    graph.add(g.PriorFactorVector(t_key, mean[0:1], g.noiseModel.Isotropic.Sigma(1, float(sig[0]))))
    graph.add(g.PriorFactorVector(w_key, mean[1:2], g.noiseModel.Isotropic.Sigma(1, float(sig[1]))))
    graph.add(g.PriorFactorVector(b_key, mean[2:5], g.noiseModel.Diagonal.Sigmas(sig[2:5])))
    values = g.Values()
    values.insert(t_key, mean[0:1].copy())
    values.insert(w_key, mean[1:2].copy())
    values.insert(b_key, mean[2:5].copy())
    return graph, values, {t_key: float(k), w_key: float(k), b_key: float(k)}


def motion(
    g: ModuleType, k_prev: int, t_prev: float, k: int, t_s: float, mean_prev: np.ndarray, params: PoseParams
) -> tuple[Any, Any, dict[int, float]]:
    """Heading WNOA and anchor factors (random walk, or turning: ``anchor_factor``) from state
    ``k_prev`` to ``k``, and the new keys' initial values at the prediction from ``mean_prev`` (9,)."""
    tp, wp, bp = pose_keys(g, k_prev)
    tn, wn, bn = pose_keys(g, k)
    dt = t_s - t_prev
    graph = g.NonlinearFactorGraph()
    graph.add(g.WnoaMotionFactorPoint1(
        g.StateData(tp, wp, t_prev), g.StateData(tn, wn, t_s), np.array([params.q_yaw]),
    ))
    var = np.diag(anchor_process_noise(dt, params.q_anchor, params.q_anchor_yaw))
    omega0 = anchor_rate(mean_prev, params.anchor_turns)  # from the same prior as the lateral factor's
    phi_b = anchor_transition(dt, omega0)
    if omega0 is None:
        graph.add(g.BetweenFactorVector(bp, bn, np.zeros(3), g.noiseModel.Diagonal.Variances(var)))
    else:
        graph.add(anchor_factor(g, bp, bn, phi_b, var))
    values = g.Values()
    values.insert(tn, np.array([mean_prev[4] + dt * mean_prev[5]]))
    values.insert(wn, np.array([mean_prev[5]]))
    values.insert(bn, phi_b @ np.asarray(mean_prev[6:9], dtype=float))
    return graph, values, {tn: float(k), wn: float(k), bn: float(k)}


def merge(g: ModuleType, parts: list[tuple[Any, Any, dict[int, float]]]) -> tuple[Any, Any, dict[int, float]]:
    """One (graph, values, timestamps) from several, in order."""
    graph, values, stamps = g.NonlinearFactorGraph(), g.Values(), {}
    for gr, va, st in parts:
        graph.push_back(gr)
        values.insert(va)
        stamps.update(st)
    return graph, values, stamps
