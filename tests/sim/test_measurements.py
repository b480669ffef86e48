"""Anisotropic measurement noise: R = sigma^2 I + sigma_along^2 h h^T along the TRUE heading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.errors import SimConfigError
from sim.measurements import MeasurementConfig, MeasurementSource
from sim.trajectories import TrajectoryConfig, make_trajectory

N = 4000


def _errors_in_track_frame(kind: str, cfg: MeasurementConfig, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Errors (N, 2) rotated into (along, across) the true heading, and the reported covs (N, 2, 2)
    rotated the same way."""
    traj = make_trajectory(TrajectoryConfig(kind=kind))  # type: ignore[arg-type]
    src = MeasurementSource(traj, cfg, np.random.default_rng(seed))
    errs, covs = [], []
    for k in range(N):
        t = 0.37 * k
        m = src.measure(t)
        assert m is not None
        yaw = traj.state(t)[4]
        rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
        errs.append(rot.T @ (m.xy - traj.state(t)[:2]))
        covs.append(rot.T @ m.cov @ rot)
    return np.array(errs), np.array(covs)


@pytest.mark.parametrize("kind", ["circle", "figure8"])
def test_sample_covariance_matches_the_reported_along_track_covariance(kind: str) -> None:
    """In the (along, across) frame R is diag(sigma^2 + s^2, sigma^2); the sample covariance of N draws
    matches it (std errors ~2%), while in the world frame the heading turns (curved paths)."""
    cfg = MeasurementConfig(sigma_m=0.1, sigma_along_m=0.3)
    errs, covs = _errors_in_track_frame(kind, cfg, seed=1)
    expected = np.diag([0.1**2 + 0.3**2, 0.1**2])
    np.testing.assert_allclose(covs, np.broadcast_to(expected, covs.shape), atol=1e-15)
    sample = np.cov(errs.T)
    assert sample[0, 0] == pytest.approx(expected[0, 0], rel=0.06)
    assert sample[1, 1] == pytest.approx(expected[1, 1], rel=0.06)
    assert abs(sample[0, 1]) < 0.05 * math.sqrt(expected[0, 0] * expected[1, 1])
    assert np.all(np.abs(errs.mean(axis=0)) < 4 * np.sqrt(np.diag(expected) / N))
    # The whitened errors are standard normal in every direction: E[e^T R^-1 e] = 2.
    maha = np.einsum("ni,nij,nj->n", errs, np.linalg.inv(covs), errs)
    assert float(maha.mean()) == pytest.approx(2.0, rel=0.05)


def test_isotropic_default_draws_exactly_what_it_always_did() -> None:
    """sigma_along_m = 0 consumes the generator as before: xy = truth + sigma * N(0, I) of the same draws,
    and cov = sigma^2 I."""
    traj = make_trajectory(TrajectoryConfig(kind="line"))
    src = MeasurementSource(traj, MeasurementConfig(sigma_m=0.1), np.random.default_rng(3))
    rng = np.random.default_rng(3)
    for k in range(50):
        m = src.measure(float(k))
        noise = rng.standard_normal(2) * 0.1
        rng.random()  # the dropout draw
        assert m is not None
        assert m.xy.tobytes() == (traj.state(float(k))[:2] + noise).tobytes()
        np.testing.assert_array_equal(m.cov, 0.1**2 * np.eye(2))


def test_along_track_is_seeded_and_validated() -> None:
    traj = make_trajectory(TrajectoryConfig(kind="circle"))
    cfg = MeasurementConfig(sigma_m=0.1, sigma_along_m=0.3, dropout_prob=0.2)
    a, b = (MeasurementSource(traj, cfg, np.random.default_rng(9)) for _ in range(2))
    for k in range(30):
        ma, mb = a.measure(float(k)), b.measure(float(k))
        assert (ma is None) == (mb is None)
        if ma is not None and mb is not None:
            assert ma.xy.tobytes() == mb.xy.tobytes() and ma.cov.tobytes() == mb.cov.tobytes()
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(SimConfigError, match="sigma_along_m"):
            MeasurementConfig(sigma_along_m=bad)
    with pytest.raises(SimConfigError, match="sigma_along_m"):
        MeasurementConfig(sigma_m=0.0, sigma_along_m=0.2)


@pytest.mark.parametrize("bad", [0, -1, 101, 2.5, True])
def test_fixes_per_step_is_validated(bad: object) -> None:
    with pytest.raises(SimConfigError, match="fixes_per_step"):
        MeasurementConfig(fixes_per_step=bad)  # type: ignore[arg-type]


def test_a_faster_source_sends_evenly_spaced_fixes_within_each_step() -> None:
    from sim.episode import run_episode
    from sim.local import local_ports
    from sim.settings import system_config_from_mapping

    cfg = system_config_from_mapping(
        {"episode": {"iterations": 2}, "planner": {"n_samples": 5}, "measurement": {"fixes_per_step": 4}}
    )
    est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner, cfg.registration)
    times: list[float] = []
    update = est.update

    def counting(t_s: float, *args: object, **kwargs: object) -> None:
        times.append(t_s)
        update(t_s, *args, **kwargs)  # type: ignore[arg-type]

    est.update = counting  # type: ignore[method-assign]
    run_episode(cfg, est, plan, seed=0)
    dt = cfg.episode.dt_s
    boot = [-j * dt for j in range(cfg.episode.bootstrap_measurements, 0, -1)]
    steps = [k * dt - j * dt / 4 for k in range(3) for j in (3, 2, 1, 0)]
    assert times == pytest.approx(boot + steps)
