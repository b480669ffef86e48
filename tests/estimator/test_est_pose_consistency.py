"""Statistical consistency with pose measurements (average NEES of the 9-state, chi-square band).

The truth is drawn from the estimator's own model: the WNOA 4-state until the first pose; at that
moment the heading, yaw rate and anchor are drawn from the augmentation prior (centred on the
estimator's nominal heading, as the model says), then the 9-state evolves by its transition and
process noise (heading WNOA, anchor random walk). Fixes and map-pose measurements (correlated
covariances) follow; the heading and anchor-yaw errors are compared modulo 2 pi.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from est_helpers import config, simulate_wnoa
from pose_helpers import random_pose_cov
from scipy.stats import chi2

from estimator import make_smoother
from estimator.pose_model import H_MAP, full_process_noise, full_transition, wrap_angle

RUNS, STEPS, FIRST_POSE = 100, 16, 3
# no lateral-velocity factor: this truth draws the heading independently of the velocity (the factor's
# own consistency is tested on a path that moves along its heading, test_est_lateral.py)
# The anchor is the world-frame random walk this truth draws (the turning anchor: test_est_anchor_turns.py).
KW = dict(
    q_c=0.01, meas_sigma=0.1, q_yaw=0.05, q_anchor=1e-3, q_anchor_yaw=1e-4, lateral_sigma_mps=None,
    anchor_turns=False,
)


def _nees(err: np.ndarray, cov: np.ndarray) -> float:
    err = err.copy()
    err[4], err[8] = wrap_angle(err[4]), wrap_angle(err[8])
    return float(err @ np.linalg.solve(cov, err))


def _run(backend: str, rng: np.random.Generator, claimed_cov_scale: float = 1.0) -> tuple[float, float]:
    """One run: NEES of the current belief (9-state) and of its one-step prediction."""
    sm = make_smoother(config(backend, **KW))
    cfg = sm.config
    times = np.cumsum(np.r_[0.0, rng.uniform(0.3, 1.5, STEPS)])
    x0 = np.r_[rng.uniform(-3, 3, 2), rng.normal(0.0, 1.0, 2)]
    truth4 = simulate_wnoa(rng, times[: FIRST_POSE + 1], cfg.q_c, x0)
    for t, x in zip(times[:FIRST_POSE], truth4[:FIRST_POSE], strict=True):
        sm.update(float(t), x[:2] + rng.normal(0.0, 0.1, 2))
    x = None
    for i in range(FIRST_POSE, STEPS + 1):
        t = float(times[i])
        if x is None:  # the first pose: draw the extra states from the augmentation prior
            heading = sm.predict(t).heading_rad
            prior_mean, prior_cov = cfg.pose_params.prior(heading)
            x = np.r_[truth4[FIRST_POSE], rng.multivariate_normal(prior_mean, prior_cov)]
        else:
            dt = t - float(times[i - 1])
            Q = full_process_noise(dt, cfg.q_c, cfg.q_yaw, cfg.q_anchor, cfg.q_anchor_yaw)
            x = full_transition(dt) @ x + rng.multivariate_normal(np.zeros(9), Q)
        if i == STEPS:
            break
        R = random_pose_cov(rng)
        z = H_MAP @ x + rng.multivariate_normal(np.zeros(3), R)
        z[2] = wrap_angle(z[2])
        sm.update(t, x[:2] + rng.normal(0.0, 0.1, 2))
        b = sm.update_pose(t, z, R * claimed_cov_scale)
        x_cur = x
    assert b.full_mean is not None and b.full_cov is not None
    p = sm.predict(float(times[STEPS]))
    assert p.full_mean is not None and p.full_cov is not None
    return _nees(x_cur - b.full_mean, b.full_cov), _nees(x - p.full_mean, p.full_cov)


@pytest.mark.parametrize("backend", ["kalman", "isam2"])
def test_average_nees_of_the_9_state_is_in_the_95pct_band(backend: str) -> None:
    rng = np.random.default_rng(77)
    cur, pred = zip(*(_run(backend, rng) for _ in range(RUNS)), strict=True)
    lo, hi = chi2.ppf([0.025, 0.975], 9 * RUNS) / RUNS
    assert lo <= np.mean(cur) <= hi, (lo, np.mean(cur), hi)
    assert lo <= np.mean(pred) <= hi, (lo, np.mean(pred), hi)


def test_nees_detects_overconfident_pose_covariances() -> None:
    """Pose covariances claimed 10x smaller than the noise drawn: the average NEES leaves the band."""
    rng = np.random.default_rng(78)
    cur = [_run("kalman", rng, claimed_cov_scale=0.1)[0] for _ in range(40)]
    assert np.mean(cur) > chi2.ppf(0.975, 9 * 40) / 40
    assert math.isfinite(float(np.mean(cur)))
