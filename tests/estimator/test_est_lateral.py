"""The lateral-velocity factor: its linearization, its config, one factor per pose-tracking state, and
what it is for: on a curved path with a constant anchor yaw offset, registrations plus position fixes
recover the anchor yaw (and the heading) instead of keeping the prior's error; NEES stays consistent."""

from __future__ import annotations

import math

import numpy as np
import pytest
from est_helpers import GTSAM_BACKENDS, config
from scipy.stats import chi2

from estimator import ConfigError, SmootherConfig, make_smoother
from estimator.pose_model import lateral_prediction, lateral_row, wrap_angle
from mua_config.loader import ConfigFileError, from_mapping

POSE_COV = np.diag([0.01**2, 0.01**2, math.radians(0.3) ** 2])


def _lateral(theta: float, v: np.ndarray) -> float:
    return -math.sin(theta) * v[0] + math.cos(theta) * v[1]


def test_linear_factor_is_the_first_order_expansion_at_its_linearization_point() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        theta0, v0 = float(rng.uniform(-4, 4)), rng.normal(0.0, 0.6, 2)
        row, rhs = lateral_row(theta0, v0)
        x0 = np.zeros(9)
        x0[2:4], x0[4] = v0, theta0
        # at the linearization point the linear residual is the nonlinear one
        assert row @ x0 - rhs == pytest.approx(_lateral(theta0, v0), abs=1e-12)
        # its gradient is the Jacobian of h (central differences)
        eps = 1e-6
        grad = [
            (_lateral(theta0, v0 + eps * e) - _lateral(theta0, v0 - eps * e)) / (2 * eps) for e in np.eye(2)
        ]
        dtheta = (_lateral(theta0 + eps, v0) - _lateral(theta0 - eps, v0)) / (2 * eps)
        np.testing.assert_allclose(row[2:5], [*grad, dtheta], atol=1e-8)
        assert np.count_nonzero(row[[0, 1, 5, 6, 7, 8]]) == 0
        # second-order error bound at a heading error d (velocity at the linearization point)
        d = float(rng.uniform(-0.5, 0.5))
        x = x0.copy()
        x[4] += d
        err = abs((row @ x - rhs) - _lateral(theta0 + d, v0))
        assert err <= float(np.linalg.norm(v0)) * d * d / 2 + 1e-12


def test_at_zero_speed_the_factor_only_says_the_velocity_is_along_the_heading() -> None:
    row, rhs = lateral_row(0.7, np.zeros(2))
    assert rhs == 0.0 and row[4] == 0.0
    np.testing.assert_allclose(row[2:4], [-math.sin(0.7), math.cos(0.7)])
    # a stationary object: finite beliefs in every backend, all equal
    beliefs = []
    for backend in (*GTSAM_BACKENDS, "kalman"):
        sm = make_smoother(config(backend, lateral_sigma_mps=0.05))
        for k in range(6):
            sm.update(float(k), [1.0, 2.0])
            b = sm.update_pose(float(k), [1.0, 2.0, 0.3], POSE_COV)
        assert b.full_mean is not None and np.all(np.isfinite(b.full_mean))
        beliefs.append(b)
    for b in beliefs[:-1]:
        np.testing.assert_allclose(b.full_mean, beliefs[-1].full_mean, atol=1e-9)  # type: ignore[arg-type]


def test_prediction_linearization_point() -> None:
    mean = np.array([0.0, 0.0, 0.3, -0.2, 1.0, 0.5, 0.0, 0.0, 0.1])
    theta0, v0 = lateral_prediction(mean, 2.0)
    assert theta0 == 2.0
    np.testing.assert_array_equal(v0, [0.3, -0.2])


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf"), -float("inf"), True, "0.1"])
def test_bad_lateral_sigma_is_refused(bad: object) -> None:
    with pytest.raises(ConfigError, match="lateral_sigma_mps"):
        SmootherConfig(lateral_sigma_mps=bad)  # type: ignore[arg-type]


def test_lateral_sigma_from_toml_and_zero_means_off() -> None:
    cfg = from_mapping(SmootherConfig, {"lateral_sigma_mps": 0.05}, "estimator")
    assert cfg.lateral_sigma_mps == 0.05 and cfg.pose_params.lateral_sigma_mps == 0.05
    zero = from_mapping(SmootherConfig, {"lateral_sigma_mps": 0}, "estimator")
    assert zero.pose_params.lateral_sigma_mps is None
    assert SmootherConfig(lateral_sigma_mps=None).pose_params.lateral_sigma_mps is None
    with pytest.raises(ConfigFileError):
        from_mapping(SmootherConfig, {"lateral_sigma_mps": "fast"}, "estimator")
    # 0, None and off agree bit for bit with poses
    runs = []
    for sigma in (0.0, None):
        sm = make_smoother(config("isam2", lateral_sigma_mps=sigma))
        for k in range(5):
            sm.update(float(k), [0.5 * k, 0.1 * k])
            b = sm.update_pose(float(k), [0.5 * k, 0.1 * k, 0.2], POSE_COV) if k >= 2 else sm.latest
        runs.append(b)
    assert runs[0] is not None and runs[1] is not None
    assert runs[0].full_mean.tobytes() == runs[1].full_mean.tobytes()  # type: ignore[union-attr]


@pytest.mark.parametrize("backend", ["isam2", "kalman"])
def test_without_pose_measurements_the_factor_changes_nothing(backend: str) -> None:
    rng = np.random.default_rng(3)
    a = make_smoother(config(backend, lateral_sigma_mps=None))
    b = make_smoother(config(backend, lateral_sigma_mps=0.05))
    for k in range(15):
        z = np.array([0.4 * k, 0.1 * k]) + rng.normal(0.0, 0.1, 2)
        ba, bb = a.update(float(k), z), b.update(float(k), z)
        assert ba.mean.tobytes() == bb.mean.tobytes() and ba.cov.tobytes() == bb.cov.tobytes()


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
def test_one_factor_per_state_not_per_measurement(backend: str) -> None:
    """Three states with pose keys, two with a fix and a pose each: three lateral factors."""
    counts = []
    for sigma in (None, 0.05):
        sm = make_smoother(config(backend, window=10, lateral_sigma_mps=sigma))
        for k in range(5):
            sm.update(float(k), [0.5 * k, 0.0])
            if k >= 2:
                sm.update_pose(float(k), [0.5 * k, 0.0, 0.0], POSE_COV)
                sm.update(float(k), [0.5 * k, 0.01])
        counts.append(sm.core.graph_size()["factors"])  # type: ignore[attr-defined]
    assert counts[1] - counts[0] == 3


def _circle_run(
    rng: np.random.Generator,
    lateral: float | None,
    *,
    n: int = 16,
    anchor: np.ndarray | None = None,
    crab_rad: float = 0.0,
    backend: str = "kalman",
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """An object on a circle (heading tangent, or ``crab_rad`` off it), fixes sigma 0.1 m at 1 Hz, and
    from the fourth state on a map pose (1 cm, 0.3 deg) with a constant ``anchor`` offset (drawn from
    the estimator's anchor prior when None), fixed in the world frame. Returns
    ``(truth (9,), mean (9,), cov (9, 9))`` per pose."""
    cfg = config(backend, lateral_sigma_mps=lateral, anchor_turns=False)  # a world-fixed anchor here
    if anchor is None:
        anchor = rng.normal(0.0, [cfg.anchor_sigma_xy_m, cfg.anchor_sigma_xy_m, cfg.anchor_sigma_yaw_rad])
    radius, speed, phase = rng.uniform(1.5, 3.0), rng.uniform(0.3, 0.7), rng.uniform(-math.pi, math.pi)
    sign = float(rng.choice([-1.0, 1.0]))
    omega = sign * speed / radius
    sm = make_smoother(cfg)
    out = []
    for k in range(n):
        a = phase + omega * k
        pos = radius * np.array([math.cos(a), math.sin(a)])
        course = a + sign * math.pi / 2  # direction of travel
        heading = course + crab_rad
        sm.update(float(k), pos + rng.normal(0.0, 0.1, 2), 0.1)
        if k < 3:
            continue
        z = np.array([pos[0] + anchor[0], pos[1] + anchor[1], heading + anchor[2]])
        b = sm.update_pose(float(k), z + rng.multivariate_normal(np.zeros(3), POSE_COV), POSE_COV)
        assert b.full_mean is not None and b.full_cov is not None
        vel = speed * np.array([math.cos(course), math.sin(course)])
        out.append((np.r_[pos, vel, heading, omega, anchor], b.full_mean, b.full_cov))
    return out


def _angle_errors_deg(run: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Per pose: |anchor yaw error| and |heading error| in degrees."""
    anchor = [abs(wrap_angle(float(x[8] - m[8]))) for x, m, _ in run]
    heading = [abs(wrap_angle(float(x[4] - m[4]))) for x, m, _ in run]
    return np.degrees(anchor), np.degrees(heading)


@pytest.mark.parametrize("backend", ["kalman", "isam2"])
def test_anchor_yaw_converges_on_a_curved_path_and_stays_at_the_prior_error_without(backend: str) -> None:
    anchor = np.array([0.05, -0.03, math.radians(20.0)])
    for seed in range(3):
        runs = [
            _circle_run(np.random.default_rng(seed), s, anchor=anchor, backend=backend) for s in (None, 0.05)
        ]
        off, on = (_angle_errors_deg(r) for r in runs)
        # without: the registration only sees theta + btheta; btheta stays near its prior mean 0
        assert np.all(off[0] > 15.0) and np.all(off[1] > 15.0), off
        # with: within a few degrees after ~8 states (5 with poses), and it stays there
        assert np.all(on[0][5:] < 3.0) and np.all(on[1][5:] < 3.0), on
        assert on[0][-1] < 2.0


def _nees(x: np.ndarray, m: np.ndarray, P: np.ndarray) -> float:
    e = x - m
    e[4], e[8] = wrap_angle(e[4]), wrap_angle(e[8])
    return float(e @ np.linalg.solve(P, e))


RUNS = 100


def test_nees_of_the_9_state_stays_consistent_with_the_factor() -> None:
    """Random circles, anchors drawn from the anchor prior: the average NEES at every step is below
    the chi-square 97.5 % bound (not overconfident) and not far below 9 either (the deterministic
    circle is easier than the WNOA model, so a little under 9 is expected)."""
    rng = np.random.default_rng(11)
    nees = np.array([[_nees(*r) for r in _circle_run(rng, 0.05)] for _ in range(RUNS)])
    lo, hi = chi2.ppf([0.025, 0.975], 9 * RUNS) / RUNS
    avg = nees.mean(axis=0)
    assert np.all(avg <= hi), (avg, hi)
    assert np.all(avg >= 0.4 * lo), (avg, lo)


def test_nees_detects_a_factor_too_tight_for_a_side_slipping_object() -> None:
    """The object crabs 25 deg off its course: a lateral sigma of 1 cm/s is overconfident and the
    average NEES leaves the band (so the consistency test above can fail)."""
    rng = np.random.default_rng(12)
    nees = np.array(
        [[_nees(*r) for r in _circle_run(rng, 0.01, crab_rad=math.radians(25.0))] for _ in range(40)]
    )
    assert nees.mean() > chi2.ppf(0.975, 9 * 40) / 40
