"""Statistical consistency on trajectories drawn from the WNOA model itself (average NEES, chi-square).

For M independent runs the summed NEES of a 4-D Gaussian error is chi-square with 4M degrees of
freedom; the average must lie in the two-sided 95% band. Both the current belief (latest state) and
the one-step predictive belief (the paper's planning input) are checked against the true state.
"""

from __future__ import annotations

import numpy as np
import pytest
from est_helpers import config, simulate_wnoa
from scipy.stats import chi2

from estimator import make_smoother

RUNS, STEPS = 120, 20
Q_C, SIGMA, INIT_VEL_VAR = 0.01, 0.1, 1.0


def _nees(err: np.ndarray, cov: np.ndarray) -> float:
    return float(err @ np.linalg.solve(cov, err))


@pytest.mark.parametrize("backend", ["isam2", "kalman"])
def test_average_nees_of_current_and_predicted_state_is_in_the_95pct_band(backend: str) -> None:
    rng = np.random.default_rng(2024)
    cur_nees, pred_nees = [], []
    for _ in range(RUNS):
        times = np.cumsum(np.r_[0.0, rng.uniform(0.3, 1.7, STEPS)])  # irregular Δt; last = execution time
        # The initial velocity is drawn from the smoother's prior; the position prior is centred on the
        # first measurement with variance 1 m² >> sigma², so it is effectively uninformative.
        x0 = np.r_[rng.uniform(-3, 3, 2), rng.normal(0.0, np.sqrt(INIT_VEL_VAR), 2)]
        truth = simulate_wnoa(rng, times, Q_C, x0)
        sm = make_smoother(config(backend, q_c=Q_C, meas_sigma=SIGMA, init_vel_var=INIT_VEL_VAR))
        for t, x in zip(times[:-1], truth[:-1], strict=True):
            b = sm.update(float(t), x[:2] + rng.normal(0.0, SIGMA, 2))
        cur_nees.append(_nees(truth[-2] - b.mean, b.cov))
        p = sm.predict(float(times[-1]))
        pred_nees.append(_nees(truth[-1] - p.mean, p.cov))
    lo, hi = chi2.ppf([0.025, 0.975], 4 * RUNS) / RUNS
    assert lo <= np.mean(cur_nees) <= hi, (lo, np.mean(cur_nees), hi)
    assert lo <= np.mean(pred_nees) <= hi, (lo, np.mean(pred_nees), hi)


def test_nees_detects_a_mismatched_motion_prior() -> None:
    """The same check fails for a smoother that assumes 100x less process noise than the truth has
    (overconfident): the band above is a test that can fail."""
    rng = np.random.default_rng(5)
    nees = []
    for _ in range(40):
        times = np.arange(STEPS, dtype=float)
        truth = simulate_wnoa(rng, times, Q_C, np.r_[0.0, 0.0, rng.normal(0.0, 1.0, 2)])
        sm = make_smoother(config("kalman", q_c=Q_C / 100, meas_sigma=SIGMA))
        for t, x in zip(times, truth, strict=True):
            b = sm.update(float(t), x[:2] + rng.normal(0.0, SIGMA, 2))
        nees.append(_nees(truth[-1] - b.mean, b.cov))
    assert np.mean(nees) > chi2.ppf(0.975, 4 * 40) / 40
