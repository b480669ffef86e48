"""The turning anchor (``anchor_turns``): its transition, its config, nothing changes without poses, and
what it is for: on a turning object with a body-fixed map offset, the object position converges at
the rate of the position fixes (~sigma / sqrt(n)) with the turning anchor, while the world-frame random
walk lags behind the turning offset (larger error, overconfident NEES)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from est_helpers import GTSAM_BACKENDS, config
from scipy.stats import chi2

from estimator import ConfigError, SmootherConfig, make_smoother
from estimator.pose_model import anchor_rate, anchor_transition, full_transition, wrap_angle
from mua_config.loader import ConfigFileError, from_mapping

SIGMA = 0.1
POSE_COV = np.diag([0.001**2, 0.001**2, math.radians(0.3) ** 2])


def test_anchor_transition_rotates_the_translation_and_keeps_the_yaw() -> None:
    np.testing.assert_array_equal(anchor_transition(1.3, None), np.eye(3))
    phi = anchor_transition(2.0, 0.2)
    c, s = math.cos(0.4), math.sin(0.4)
    np.testing.assert_allclose(phi, [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], atol=1e-15)
    full = full_transition(2.0, 0.2)
    np.testing.assert_array_equal(full[6:9, 6:9], phi)
    np.testing.assert_array_equal(full[:6, :6], full_transition(2.0)[:6, :6])
    mean = np.array([0.0, 0.0, 0.3, -0.2, 1.0, 0.5, 0.1, 0.0, 0.1])
    assert anchor_rate(mean, True) == 0.5 and anchor_rate(mean, False) is None
    # exact for a constant turn rate: two steps of dt equal one of 2 dt
    np.testing.assert_allclose(
        anchor_transition(0.7, 0.3) @ anchor_transition(0.7, 0.3), anchor_transition(1.4, 0.3), atol=1e-15
    )


@pytest.mark.parametrize("bad", [1, 0, "true", None, 1.0])
def test_anchor_turns_must_be_a_bool(bad: object) -> None:
    with pytest.raises(ConfigError, match="anchor_turns"):
        SmootherConfig(anchor_turns=bad)  # type: ignore[arg-type]


def test_anchor_turns_from_toml() -> None:
    for value in (True, False):
        cfg = from_mapping(SmootherConfig, {"anchor_turns": value}, "estimator")
        assert cfg.anchor_turns is value and cfg.pose_params.anchor_turns is value
    with pytest.raises(ConfigFileError):
        from_mapping(SmootherConfig, {"anchor_turns": "yes"}, "estimator")


@pytest.mark.parametrize("backend", [*GTSAM_BACKENDS, "kalman"])
def test_without_pose_measurements_anchor_turns_changes_nothing(backend: str) -> None:
    rng = np.random.default_rng(3)
    a = make_smoother(config(backend, anchor_turns=False))
    b = make_smoother(config(backend, anchor_turns=True))
    for k in range(15):
        z = np.array([0.4 * k, 0.1 * k]) + rng.normal(0.0, 0.1, 2)
        ba, bb = a.update(float(k), z), b.update(float(k), z)
        assert ba.mean.tobytes() == bb.mean.tobytes() and ba.cov.tobytes() == bb.cov.tobytes()


@pytest.mark.parametrize("backend", GTSAM_BACKENDS)
def test_the_turning_anchor_replaces_the_random_walk_factor(backend: str) -> None:
    """Same number of factors (one anchor factor per state either way), different anchor estimates."""
    res = []
    for turns in (False, True):
        sm = make_smoother(config(backend, anchor_turns=turns))
        for k in range(6):
            yaw = 0.3 * k
            sm.update(float(k), [math.cos(yaw), math.sin(yaw)])
            b = sm.update_pose(float(k), [math.cos(yaw) + 0.1, math.sin(yaw), yaw + 1.8], POSE_COV)
        res.append((sm.core.graph_size()["factors"], b.full_mean))  # type: ignore[attr-defined]
    assert res[0][0] == res[1][0]
    assert np.max(np.abs(res[0][1][6:8] - res[1][1][6:8])) > 1e-3


def _turning_run(seed: int, turns: bool, n: int = 16) -> np.ndarray:
    """An object on a circle at 0.2 rad/s (radius 2 m), fixes sigma 0.1 m at 1 Hz, and at every state a
    map pose (1 mm, 0.3 deg) with a body-fixed anchor of 0.15 m and +-20 deg. Returns per state
    ``(position error norm, NEES of the 9-state)``."""
    rng = np.random.default_rng(seed)
    sm = make_smoother(config("kalman", anchor_turns=turns))
    omega = 0.2 * float(rng.choice([-1.0, 1.0]))
    phase, ang = rng.uniform(-math.pi, math.pi, 2)
    a = 0.15 * np.array([math.cos(ang), math.sin(ang)])
    alpha = math.radians(20.0) * float(rng.choice([-1.0, 1.0]))
    out = []
    for k in range(n):
        ph = phase + omega * k
        pos = 2.0 * np.array([math.cos(ph), math.sin(ph)])
        heading = ph + math.copysign(math.pi / 2, omega)
        c, s = math.cos(heading), math.sin(heading)
        b_xy = np.array([[c, -s], [s, c]]) @ a  # the offset is fixed to the body
        sm.update(float(k), pos + rng.normal(0.0, SIGMA, 2), SIGMA)
        z = np.r_[pos + b_xy, heading + alpha] + rng.multivariate_normal(np.zeros(3), POSE_COV)
        b = sm.update_pose(float(k), z, POSE_COV)
        assert b.full_mean is not None and b.full_cov is not None
        truth = np.r_[pos, 0.4 * np.array([c, s]), heading, omega, b_xy, alpha]
        e = truth - b.full_mean
        e[4], e[8] = wrap_angle(e[4]), wrap_angle(e[8])
        out.append((float(np.linalg.norm(e[:2])), float(e @ np.linalg.solve(b.full_cov, e))))
    return np.array(out)


RUNS = 40


def test_turning_anchor_converges_like_the_fixes_and_the_random_walk_lags() -> None:
    turn = np.array([_turning_run(s, True) for s in range(RUNS)])
    walk = np.array([_turning_run(s, False) for s in range(RUNS)])
    rms_turn = np.sqrt((turn[:, :, 0] ** 2).mean(axis=0))
    rms_walk = np.sqrt((walk[:, :, 0] ** 2).mean(axis=0))
    n = np.arange(1, turn.shape[1] + 1)
    bound = SIGMA * math.sqrt(2.0) / np.sqrt(n)  # RMS of the 2-D error of n averaged fixes
    # from ~10 states on: the turning anchor within 30 % of sigma sqrt(2 / n) ...
    assert np.all(rms_turn[9:] < 1.3 * bound[9:]), (rms_turn, bound)
    # ... the random walk at least twice as far off, and worse than the fixes' rate
    assert np.all(rms_walk[9:] > 2.0 * rms_turn[9:]), (rms_walk, rms_turn)
    assert np.all(rms_walk[9:] > 2.0 * bound[9:])
    # NEES: the turning anchor is not overconfident (below the 97.5 % bound of the average) from the
    # second state on (the first one's heading prior is the nominal heading of a zero velocity, the
    # same with or without the turning anchor); the random walk becomes overconfident as the offset
    # turns away from it
    hi = chi2.ppf(0.975, 9 * RUNS) / RUNS
    nees_turn, nees_walk = turn[:, :, 1].mean(axis=0), walk[:, :, 1].mean(axis=0)
    assert nees_turn[0] == nees_walk[0]
    assert np.all(nees_turn[1:] < hi), nees_turn
    assert nees_turn[-1] > 2.0  # and not wildly underconfident either
    assert nees_walk[-1] > hi, nees_walk
