"""The WNOA motion model and Belief, against closed forms and statistics (paper Sec. GP predictor)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad_vec

from estimator import Belief, ConfigError, TimeOrderError
from estimator.belief import heading_from_velocity
from estimator.motion import process_noise, propagate, transition

dts = st.floats(0.0, 5.0)
qcs = st.floats(1e-4, 1.0)


@settings(max_examples=20, deadline=None)
@given(dt=st.floats(0.01, 5.0), q_c=qcs)
def test_q_is_the_integral_of_the_driven_noise(dt: float, q_c: float) -> None:
    """Q(dt) = ∫_0^dt Φ(s) L Q_C Lᵀ Φ(s)ᵀ ds with L = [0; I] (acceleration drives the velocity)."""
    L = np.vstack([np.zeros((2, 2)), np.eye(2)])

    def integrand(s: float) -> np.ndarray:
        phi = transition(s)
        return phi @ L @ (q_c * np.eye(2)) @ L.T @ phi.T

    expected, _ = quad_vec(integrand, 0.0, dt, epsabs=1e-14, epsrel=1e-12)
    np.testing.assert_allclose(process_noise(dt, q_c), expected, rtol=1e-9, atol=1e-14)


@settings(max_examples=30, deadline=None)
@given(a=dts, b=dts, q_c=qcs)
def test_phi_and_q_compose_over_split_intervals(a: float, b: float, q_c: float) -> None:
    """Φ(a+b) = Φ(b)Φ(a) and Q(a+b) = Φ(b)Q(a)Φ(b)ᵀ + Q(b): predicting in two steps equals one step."""
    np.testing.assert_allclose(transition(a + b), transition(b) @ transition(a), atol=1e-12)
    composed = transition(b) @ process_noise(a, q_c) @ transition(b).T + process_noise(b, q_c)
    np.testing.assert_allclose(process_noise(a + b, q_c), composed, rtol=1e-10, atol=1e-13)


@settings(max_examples=20, deadline=None)
@given(dt=dts, q_c=qcs)
def test_q_is_symmetric_psd_and_zero_at_zero_dt(dt: float, q_c: float) -> None:
    Q = process_noise(dt, q_c)
    np.testing.assert_array_equal(Q, Q.T)
    assert np.linalg.eigvalsh(Q).min() >= -1e-12 * max(1.0, float(np.abs(Q).max()))
    np.testing.assert_array_equal(process_noise(0.0, q_c), np.zeros((4, 4)))
    np.testing.assert_array_equal(transition(0.0), np.eye(4))


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_motion_rejects_bad_dt_and_q_c(bad: float) -> None:
    with pytest.raises(ConfigError):
        transition(bad)
    with pytest.raises(ConfigError):
        process_noise(bad, 0.01)
    with pytest.raises(ConfigError):
        process_noise(1.0, bad)


def test_belief_predict_is_the_closed_form_and_keeps_heading() -> None:
    cov = np.diag([0.01, 0.02, 0.03, 0.04])
    b = Belief(t=2.0, mean=np.array([1.0, 2.0, 0.3, -0.4]), cov=cov, q_c=0.01, prev_heading_rad=1.0)
    p = b.predict(3.5)
    mean, c = propagate(b.mean, b.cov, 1.5, 0.01)
    np.testing.assert_allclose(p.mean, [1.0 + 1.5 * 0.3, 2.0 - 1.5 * 0.4, 0.3, -0.4])
    np.testing.assert_allclose(p.mean, mean)
    np.testing.assert_allclose(p.cov, c)
    assert p.t == 3.5 and p.q_c == b.q_c
    assert p.prev_heading_rad == pytest.approx(math.atan2(-0.4, 0.3))  # heading of b, not b's fallback
    # predict(t) at the belief's own time changes nothing but the fallback heading
    same = b.predict(2.0)
    np.testing.assert_array_equal(same.mean, b.mean)
    np.testing.assert_allclose(same.cov, b.cov, atol=1e-18)
    with pytest.raises(TimeOrderError):
        b.predict(1.9)
    with pytest.raises(TimeOrderError):
        b.predict(math.nan)


def test_belief_sampling_matches_mean_and_cov() -> None:
    A = np.array([[1.0, 0.2, 0.0, 0.1], [0.0, 0.5, 0.3, 0.0], [0.0, 0.0, 0.4, 0.2], [0.0, 0.0, 0.0, 0.3]])
    cov = A @ A.T
    b = Belief(t=0.0, mean=np.array([1.0, -2.0, 0.5, 0.25]), cov=cov)
    n = 200_000
    s = b.sample(np.random.default_rng(7), n)
    assert s.shape == (n, 4)
    # 5-sigma bounds of the sample mean and sample covariance (normal theory)
    np.testing.assert_allclose(s.mean(axis=0), b.mean, atol=5 * np.sqrt(np.diag(cov).max() / n))
    sd_cov = np.sqrt((cov**2 + np.outer(np.diag(cov), np.diag(cov))) / n)
    assert np.all(np.abs(np.cov(s.T) - cov) <= 5 * sd_cov)
    # same seed, same samples
    np.testing.assert_array_equal(b.sample(np.random.default_rng(7), 5), s[:5])


def test_belief_sampling_of_a_singular_cov_is_exact() -> None:
    b = Belief(t=0.0, mean=np.array([1.0, 2.0, 3.0, 4.0]), cov=np.zeros((4, 4)))
    np.testing.assert_array_equal(b.sample(np.random.default_rng(0), 3), np.tile(b.mean, (3, 1)))
    rank1 = Belief(t=0.0, mean=np.zeros(4), cov=np.diag([1.0, 0.0, 0.0, 0.0]))
    s = rank1.sample(np.random.default_rng(1), 100)
    np.testing.assert_allclose(s[:, 1:], 0.0, atol=1e-12)
    with pytest.raises(ConfigError):
        b.sample(np.random.default_rng(0), 0)


def test_heading_rule_and_low_speed_fallback() -> None:
    moving = Belief(t=0.0, mean=np.array([0.0, 0.0, -0.3, 0.3]), cov=np.eye(4), prev_heading_rad=0.7)
    assert moving.heading_rad == pytest.approx(3 * math.pi / 4)
    slow = Belief(t=0.0, mean=np.array([0.0, 0.0, 0.01, -0.02]), cov=np.eye(4), prev_heading_rad=0.7)
    assert slow.heading_rad == 0.7  # below the 0.05 m/s threshold: keep the previous nominal heading
    assert slow.with_prev_heading(-1.0).heading_rad == -1.0
    # the fallback flows on through predictions of a slow belief
    assert slow.predict(5.0).heading_rad == 0.7
    h = heading_from_velocity(np.array([1.0, 0.0, 0.001]), np.array([0.0, 2.0, 0.0]), 9.0, 0.05)
    np.testing.assert_allclose(h, [0.0, math.pi / 2, 9.0])


def test_sample_headings_use_nominal_heading_below_threshold() -> None:
    b = Belief(t=0.0, mean=np.array([0.0, 0.0, 0.0, 1.0]), cov=np.eye(4) * 0.0, prev_heading_rad=0.0)
    samples = np.array([[0, 0, 1.0, 0.0], [0, 0, 0.0, -1.0], [0, 0, 0.01, 0.01]])
    np.testing.assert_allclose(b.sample_headings(samples), [0.0, -math.pi / 2, math.pi / 2])


def test_belief_is_validated_and_immutable() -> None:
    with pytest.raises(ConfigError):
        Belief(t=0.0, mean=np.zeros(3), cov=np.eye(4))
    with pytest.raises(ConfigError):
        Belief(t=0.0, mean=np.zeros(4), cov=np.eye(3))
    with pytest.raises(ConfigError):
        Belief(t=math.nan, mean=np.zeros(4), cov=np.eye(4))
    b = Belief(t=0.0, mean=np.zeros(4), cov=np.eye(4))
    with pytest.raises(ValueError):
        b.mean[0] = 1.0
