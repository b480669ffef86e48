"""White-noise-on-acceleration (constant-velocity) GP motion prior, paper Sec. "One-step GP predictor".

State ``x = [px, py, vx, vy]``; continuous acceleration noise with power spectral density
``Q_C = q_c I``. For any ``dt >= 0`` (measurements may arrive at irregular times)::

    Phi(dt) = [[I, dt I], [0, I]]
    Q(dt)   = [[dt^3/3 Q_C, dt^2/2 Q_C], [dt^2/2 Q_C, dt Q_C]]

``propagate_either_way`` is the prediction a measurement check uses for a fix of any time, earlier
than the belief included: ``Phi(dt)`` with ``dt < 0`` and ``Q(|dt|)`` added, which only widens a gate.
"""

from __future__ import annotations

import numpy as np

from estimator.errors import ConfigError


def transition(dt_s: float) -> np.ndarray:
    """State transition ``Phi(dt)``, shape (4, 4)."""
    if not np.isfinite(dt_s) or dt_s < 0.0:
        raise ConfigError(f"dt must be finite and >= 0, got {dt_s!r}")
    phi = np.eye(4)
    phi[0, 2] = phi[1, 3] = dt_s
    return phi


def process_noise(dt_s: float, q_c: float) -> np.ndarray:
    """Discrete process noise ``Q(dt)`` of the WNOA prior, shape (4, 4), symmetric PSD."""
    if not np.isfinite(dt_s) or dt_s < 0.0:
        raise ConfigError(f"dt must be finite and >= 0, got {dt_s!r}")
    if not np.isfinite(q_c) or q_c < 0.0:
        raise ConfigError(f"q_c must be finite and >= 0, got {q_c!r}")
    q = np.zeros((4, 4))  # written out: np.block costs more than the rest of a prediction
    q[0, 0] = q[1, 1] = dt_s**3 / 3.0 * q_c
    q[0, 2] = q[1, 3] = q[2, 0] = q[3, 1] = dt_s**2 / 2.0 * q_c
    q[2, 2] = q[3, 3] = dt_s * q_c
    return q


def propagate(mean: np.ndarray, cov: np.ndarray, dt_s: float, q_c: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form prediction ``(Phi mu, Phi Sigma Phi^T + Q)`` over ``dt_s`` (paper Eqs. 4-5)."""
    phi = transition(dt_s)
    new_cov = phi @ cov @ phi.T + process_noise(dt_s, q_c)
    return phi @ mean, 0.5 * (new_cov + new_cov.T)


def propagate_either_way(
    mean: np.ndarray, cov: np.ndarray, dt_s: float, q_c: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi(dt) mu, Phi(dt) Sigma Phi(dt)^T + Q(|dt|))`` for ``dt_s`` of either sign, shapes (4,), (4, 4).

    Backward (a late fix) it is no inverse of ``propagate``: the process noise is added, not removed,
    so a check against it is never stricter than the truth."""
    if not np.isfinite(dt_s):
        raise ConfigError(f"dt must be finite, got {dt_s!r}")
    phi = np.eye(4)
    phi[0, 2] = phi[1, 3] = dt_s
    new_cov = phi @ cov @ phi.T + process_noise(abs(dt_s), q_c)
    return phi @ mean, 0.5 * (new_cov + new_cov.T)
