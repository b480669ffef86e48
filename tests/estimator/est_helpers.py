"""Shared helpers for the estimator tests: WNOA trajectory simulation and measurement sequences."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from estimator import Belief, Smoother, SmootherConfig, make_smoother
from estimator.motion import process_noise, transition

GTSAM_BACKENDS = ("isam2", "batch")


def kalman_twin(smoother: Smoother) -> Smoother:
    """A ``kalman`` smoother with the same settings (the exact reference)."""
    return make_smoother(replace(smoother.config, backend="kalman", robust=None))


def simulate_wnoa(
    rng: np.random.Generator, times: np.ndarray, q_c: float, x0: np.ndarray
) -> np.ndarray:
    """True states (n, 4) at ``times`` (n,), drawn from the WNOA prior itself, starting at ``x0`` (4,)."""
    states = np.empty((len(times), 4))
    states[0] = x0
    for i in range(1, len(times)):
        dt = times[i] - times[i - 1]
        w = rng.multivariate_normal(np.zeros(4), process_noise(dt, q_c)) if dt > 0 else np.zeros(4)
        states[i] = transition(dt) @ states[i - 1] + w
    return states


def assert_beliefs_match(a: Belief, b: Belief, atol: float = 1e-9) -> None:
    """Same time, mean and covariance to ``atol``."""
    assert a.t == b.t
    np.testing.assert_allclose(a.mean, b.mean, rtol=0.0, atol=atol)
    np.testing.assert_allclose(a.cov, b.cov, rtol=0.0, atol=atol)


def config(backend: str, **kw: object) -> SmootherConfig:
    """A config with the paper's defaults and overrides ``kw``."""
    return SmootherConfig(backend=backend, **kw)  # type: ignore[arg-type]
