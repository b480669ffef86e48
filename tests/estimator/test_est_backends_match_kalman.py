"""Every GTSAM backend's latest belief equals the full-history Kalman filter (to ~1e-14).

Random sequences with irregular Δt, repeated timestamps (two sources), per-measurement sigma or full
anisotropic 2x2 covariance, and random windows: the fixed-lag smoothers marginalize dropped states into
a prior, so their current and one-step predictive beliefs must match ``kalman`` to 1e-9 at every step.
"""

from __future__ import annotations

import numpy as np
import pytest
from est_helpers import GTSAM_BACKENDS, assert_beliefs_match, config
from hypothesis import given, settings
from hypothesis import strategies as st

from estimator import make_smoother


@st.composite
def anisotropic_covs(draw: st.DrawFn) -> np.ndarray:
    """R = Rot(a) diag(s1^2, s2^2) Rot(a)^T with axis stds 0.01..0.5 m (condition number up to 2,500)."""
    s1, s2 = draw(st.floats(0.01, 0.5)), draw(st.floats(0.01, 0.5))
    a = draw(st.floats(-np.pi, np.pi))
    c, s = np.cos(a), np.sin(a)
    rot = np.array([[c, -s], [s, c]])
    R = rot @ np.diag([s1**2, s2**2]) @ rot.T
    return 0.5 * (R + R.T)


def test_tiny_correlations_are_not_dropped() -> None:
    """GTSAM's "smart" Gaussian.Covariance makes |off-diagonal| < 1e-9 diagonal; the backends must not
    (found by hypothesis: a 2e-10 correlation moved the mean 1.2e-9 off the Kalman answer)."""
    R = np.array([[0.25, 2.34375e-10], [2.34375e-10, 0.015625]])
    for backend in GTSAM_BACKENDS:
        sm, ref = (make_smoother(config(b, meas_sigma=0.25)) for b in (backend, "kalman"))
        assert_beliefs_match(sm.update(0.0, [0.0, 2.0]), ref.update(0.0, [0.0, 2.0]))
        assert_beliefs_match(sm.update(0.0, [0.0, 0.0], cov=R), ref.update(0.0, [0.0, 0.0], cov=R), 1e-13)


step = st.tuples(
    st.one_of(st.just(0.0), st.floats(0.01, 3.0)),  # Δt; 0 = another measurement of the same state
    st.floats(-5.0, 5.0), st.floats(-5.0, 5.0),
    st.one_of(st.none(), st.floats(0.01, 0.5)),  # per-measurement sigma override
    st.one_of(st.none(), anisotropic_covs()),  # per-measurement full covariance (overrides sigma)
)


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
@settings(max_examples=40, deadline=None)
@given(
    t0=st.floats(-1e3, 1e6), steps=st.lists(step, min_size=1, max_size=18), window=st.integers(2, 6),
    q_c=st.floats(1e-3, 0.1), meas_sigma=st.floats(0.05, 0.3), init_pos_var=st.floats(0.1, 4.0),
    init_vel_var=st.floats(0.1, 4.0),
)
def test_backend_equals_kalman_on_random_sequences(
    backend: str, t0: float, steps: list[tuple[float, float, float, float | None, np.ndarray | None]],
    window: int,
    q_c: float, meas_sigma: float, init_pos_var: float, init_vel_var: float,
) -> None:
    kw = dict(
        q_c=q_c, meas_sigma=meas_sigma, window=window, init_pos_var=init_pos_var, init_vel_var=init_vel_var,
    )
    sm = make_smoother(config(backend, **kw))
    ref = make_smoother(config("kalman", **kw))
    t = t0
    for i, (dt, x, y, sigma, cov) in enumerate(steps):
        t = t + dt if i else t
        b = sm.update(t, np.array([x, y]), sigma, cov=cov)
        r = ref.update(t, np.array([x, y]), sigma, cov=cov)
        assert_beliefs_match(b, r)
        assert b.backend == backend and r.backend == "kalman"
        assert b.prev_heading_rad == pytest.approx(r.prev_heading_rad, abs=1e-6)
        assert_beliefs_match(sm.predict(t + 1.0), ref.predict(t + 1.0))
    assert sm.n_updates == ref.n_updates == len(steps)


@pytest.mark.parametrize("backend", (*GTSAM_BACKENDS, "kalman"))
def test_isotropic_cov_is_the_same_as_sigma(backend: str) -> None:
    """cov = sigma^2 I is the sigma path (the two noise models describe one Gaussian)."""
    a, b = make_smoother(config(backend)), make_smoother(config(backend))
    rng = np.random.default_rng(5)
    for k in range(12):
        z = np.array([0.5 * k, 0.0]) + rng.normal(0.0, 0.1, 2)
        assert_beliefs_match(a.update(float(k), z, 0.2), b.update(float(k), z, cov=0.04 * np.eye(2)), 1e-12)


def test_along_track_cov_closed_form_first_update() -> None:
    """First measurement, prior P0 = p I: posterior position cov = (P0^-1 + R^-1)^-1 in closed form, and
    it is anisotropic with its long axis along the large-variance direction of R."""
    h = np.array([np.cos(0.7), np.sin(0.7)])
    R = 0.01 * np.eye(2) + 0.09 * np.outer(h, h)
    expected = np.linalg.inv(np.eye(2) / 2.0 + np.linalg.inv(R))
    for backend in (*GTSAM_BACKENDS, "kalman"):
        b = make_smoother(config(backend, init_pos_var=2.0)).update(0.0, np.array([1.0, 2.0]), cov=R)
        np.testing.assert_allclose(b.cov[:2, :2], expected, atol=1e-12)
        w, v = np.linalg.eigh(b.cov[:2, :2])
        assert w[1] > 5.0 * w[0] and abs(abs(v[:, 1] @ h) - 1.0) < 1e-9


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
def test_long_regular_sequence_matches_kalman_beyond_the_window(backend: str) -> None:
    """Many more steps than the window (the marginal prior carries everything dropped)."""
    rng = np.random.default_rng(3)
    sm, ref = make_smoother(config(backend, window=4)), make_smoother(config("kalman"))
    for k in range(60):
        z = np.array([0.5 * k, 0.1 * k]) + rng.normal(0.0, 0.1, 2)
        assert_beliefs_match(sm.update(float(k), z), ref.update(float(k), z))
    assert_beliefs_match(sm.predict(60.0), ref.predict(60.0))


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
def test_window_keeps_exactly_window_states_with_irregular_dt(backend: str) -> None:
    """Key timestamps are state indices and lag = window - 1, so Δt does not change what is kept."""
    rng = np.random.default_rng(4)
    window = 5
    sm = make_smoother(config(backend, window=window))
    t = 0.0
    for k in range(30):
        t += float(rng.choice([0.01, 0.3, 2.5, 7.0]))
        sm.update(t, rng.normal(size=2))
        assert sm.core.graph_size()["values"] == 2 * min(k + 1, window)  # type: ignore[attr-defined]


def test_equal_timestamps_are_a_second_measurement_of_the_same_state() -> None:
    """Two sources at one time: no new state; the same as one measurement with the fused value."""
    for backend in (*GTSAM_BACKENDS, "kalman"):
        sm = make_smoother(config(backend, meas_sigma=0.1))
        fused = make_smoother(config(backend, meas_sigma=0.1))
        sm.update(0.0, np.array([0.0, 0.0]))
        fused.update(0.0, np.array([0.0, 0.0]))
        a = sm.update(1.0, np.array([1.0, 0.0]))
        b = sm.update(1.0, np.array([1.2, 0.2]))
        # the information form: two sigma=0.1 measurements = their mean at sigma 0.1/sqrt(2)
        c = fused.update(1.0, np.array([1.1, 0.1]), 0.1 / np.sqrt(2.0))
        assert a.t == b.t == 1.0
        assert_beliefs_match(b, c, atol=1e-12)
        assert np.trace(b.cov) < np.trace(a.cov)
        if backend != "kalman":
            assert sm.core.graph_size()["values"] == 4  # type: ignore[attr-defined]
