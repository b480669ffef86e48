"""The windowed NIS monitor (``estimator.consistency``): quiet on the model's own motion at its stated
false-alarm rate, firing on an object that crabs sideways to its heading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator.belief import Belief
from estimator.consistency import ConsistencyConfig, ConsistencyMonitor, fix_nis, pose_nis
from estimator.errors import ConfigError, InvalidMeasurementError
from estimator.smoother import Smoother, SmootherConfig

SIGMA_M = 0.1
Q_C = 0.01
ALPHA = 0.01  # two-sided: "high" fires at alpha / 2 = 0.5 % per check on the model's own motion


def _wnoa_track(rng: np.random.Generator, n: int, dt: float = 1.0) -> np.ndarray:
    """Positions (n, 2) of the smoother's own motion model: white-noise-on-acceleration, q_c."""
    F = np.array([[1, dt], [0, 1]])
    Q = Q_C * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    L = np.linalg.cholesky(Q)
    out = np.zeros((n, 2))
    for axis in range(2):
        x = np.array([0.0, rng.normal(0.0, 0.5)])
        for k in range(n):
            out[k, axis] = x[0]
            x = F @ x + L @ rng.standard_normal(2)
    return out


def test_quiet_on_the_model_s_own_motion_at_the_stated_rate() -> None:
    rng = np.random.default_rng(7)
    checks = fired = 0
    nis_all: list[float] = []
    for _ in range(60):
        track = _wnoa_track(rng, 40)
        sm = Smoother(SmootherConfig(q_c=Q_C, meas_sigma=SIGMA_M, init_pos_var=1.0, init_vel_var=1.0))
        mon = ConsistencyMonitor(ConsistencyConfig(window=10, alpha=ALPHA))
        for k, p in enumerate(track):
            z = p + rng.normal(0.0, SIGMA_M, 2)
            if k >= 3:  # past the prior's start-up
                nis = fix_nis(sm.predict(float(k)), z, SIGMA_M**2 * np.eye(2))
                nis_all.append(nis)
                status = mon.add(nis, 2)
                if status != "warming":
                    checks += 1
                    fired += status == "high"
            sm.update(float(k), z)
    assert checks > 1500
    assert abs(np.mean(nis_all) - 2.0) < 0.15  # chi-square with 2 degrees of freedom
    assert fired / checks <= 2.0 * ALPHA / 2.0, f"false alarms {fired}/{checks}"


def test_fires_on_a_crabbing_object() -> None:
    """The object moves along its heading (x, 0.5 m/s) for 12 s, so the map's anchor yaw is learnt,
    then crabs sideways (+y) with its heading, measured by registrations, still 0: the lateral-velocity
    factor says it moves along x, and the data keep disagreeing. (A crab from the start cannot be told
    from a map anchored 90 degrees off: registrations measure heading + anchor.)"""
    rng = np.random.default_rng(3)
    sm = Smoother(SmootherConfig(q_c=Q_C, meas_sigma=SIGMA_M, lateral_sigma_mps=0.1))
    pose_cov = np.diag([0.002**2, 0.002**2, math.radians(0.3) ** 2])
    before: list[str] = []
    after: list[str] = []
    mon = ConsistencyMonitor(ConsistencyConfig(window=10, alpha=ALPHA))
    for k in range(30):
        truth = np.array([0.5 * min(k, 12), 0.5 * max(k - 12, 0)])
        z = truth + rng.normal(0.0, SIGMA_M, 2)
        out = before if k <= 12 else after
        if k >= 3:
            out.append(mon.add(fix_nis(sm.predict(float(k)), z, SIGMA_M**2 * np.eye(2)), 2))
        sm.update(float(k), z)
        reg = np.array([truth[0] + 0.05, truth[1] - 0.03, 0.0]) + rng.normal(0.0, 0.002, 3)
        if k >= 4:
            out.append(mon.add(pose_nis(sm.predict(float(k)), reg, pose_cov), 3))
        sm.update_pose(float(k), reg, pose_cov)
    assert "high" not in before, before
    assert after[-1] == "high" and after.count("high") >= len(after) // 2, after


def test_band_and_record() -> None:
    mon = ConsistencyMonitor(ConsistencyConfig(window=3, alpha=0.05))
    assert mon.add(2.0, 2) == "warming"
    mon.add(2.0, 2)
    assert mon.add(2.0, 2) == "consistent"
    total, lo, hi = mon.band()
    assert total == 6.0 and lo < 6.0 < hi
    assert mon.add(100.0, 2) == "high"
    assert mon.to_record()["status"] == "high" and mon.to_record()["n"] == 3
    for _ in range(3):
        mon.add(0.0, 3)
    assert mon.status == "low"


@pytest.mark.parametrize(
    ("nis", "dof"), [(-1.0, 2), (math.nan, 2), (1.0, 0), (1.0, 4), (True, 2), (1.0, 2.0)]
)
def test_bad_values_are_one_line_errors_with_nothing_changed(nis: object, dof: object) -> None:
    mon = ConsistencyMonitor(ConsistencyConfig(window=2))
    mon.add(1.0, 2)
    before = mon.to_record()
    with pytest.raises(InvalidMeasurementError, match="consistency"):
        mon.add(nis, dof)  # type: ignore[arg-type]
    assert mon.to_record() == before and mon.refused == 1


@pytest.mark.parametrize(
    "kw", [{"window": 0}, {"window": 2.5}, {"alpha": 0.0}, {"alpha": 1.0}, {"alpha": True}]
)
def test_bad_config_is_a_one_line_error(kw: dict) -> None:
    with pytest.raises(ConfigError, match="consistency"):
        ConsistencyConfig(**kw)


def test_bad_measurements_are_one_line_errors() -> None:
    sm = Smoother(SmootherConfig())
    b = sm.update(0.0, [0.0, 0.0])
    with pytest.raises(InvalidMeasurementError, match="fix_nis"):
        fix_nis(b, np.zeros(3), np.eye(2))
    with pytest.raises(InvalidMeasurementError, match="pose_nis"):
        pose_nis(b, np.array([0.0, 0.0, math.nan]), np.eye(3))


def test_smoother_switch_puts_the_status_on_the_belief_and_off_changes_nothing() -> None:
    rng = np.random.default_rng(5)
    track = _wnoa_track(rng, 25)
    on = Smoother(SmootherConfig(q_c=Q_C, consistency_window=5))
    off = Smoother(SmootherConfig(q_c=Q_C))
    statuses = []
    for k, p in enumerate(track):
        z = p + rng.normal(0.0, SIGMA_M, 2)
        b_on, b_off = on.update(float(k), z), off.update(float(k), z)
        np.testing.assert_array_equal(b_on.mean, b_off.mean)
        assert b_off.consistency == "" and "consistency" not in b_off.to_dict()
        statuses.append(b_on.consistency)
    assert statuses[:4] == ["warming"] * 4 and statuses[-1] == "consistent"
    b = on.update(25.0, track[-1] + np.array([5.0, 5.0]))  # a 7 m jump: far outside the model
    assert b.consistency == "high"
    assert Belief.from_dict(b.to_dict()).consistency == "high"
    assert on.predict(26.0).consistency == "high"


@pytest.mark.parametrize("kw", [{"consistency_window": -1}, {"consistency_alpha": 0.0}])
def test_bad_smoother_switch_is_a_one_line_error(kw: dict) -> None:
    with pytest.raises(ConfigError, match="consistency"):
        SmootherConfig(**kw)
