"""Scenarios for the pose-tracking tests: a true planar motion with heading, the map anchor, position
fixes and map-pose measurements at (possibly equal) times, and an out-of-order arrival order."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from estimator import Belief, Smoother, TooOldError


@dataclass(frozen=True)
class Meas:
    """One measurement: ``kind`` "fix" (z (2,), sigma) or "pose" (z (3,), cov (3, 3))."""

    t: float
    kind: str
    z: np.ndarray
    sigma: float | None = None
    cov: np.ndarray | None = None


def feed(sm: Smoother, m: Meas) -> Belief:
    if m.kind == "fix":
        return sm.update(m.t, m.z, m.sigma)
    assert m.cov is not None
    return sm.update_pose(m.t, m.z, m.cov)


def scenario(rng: np.random.Generator, n: int, p_pose: float, wrap_offsets: bool = True) -> list[Meas]:
    """``n`` measurements in time order (first one a fix) of an object moving at ~0.5 m/s while turning,
    seen with a constant map anchor offset; pose yaws get random multiples of 2 pi."""
    t = float(rng.uniform(-10.0, 10.0))
    pos = rng.normal(size=2)
    yaw, omega, speed = float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(-0.5, 0.5)), 0.5
    anchor = np.array([*rng.normal(0.0, 0.1, 2), rng.normal(0.0, 0.2)])
    out: list[Meas] = []
    for i in range(n):
        dt = 0.0 if (i and rng.random() < 0.15) else float(rng.uniform(0.05, 1.5))
        t += dt if i else 0.0
        pos = pos + dt * speed * np.array([math.cos(yaw), math.sin(yaw)])
        yaw += dt * omega
        if i == 0 or rng.random() >= p_pose:
            sigma = float(rng.uniform(0.05, 0.3))
            out.append(Meas(t, "fix", pos + rng.normal(0.0, sigma, 2), sigma=sigma))
        else:
            cov = random_pose_cov(rng)
            z = np.array([pos[0] + anchor[0], pos[1] + anchor[1], yaw + anchor[2]])
            z = z + rng.multivariate_normal(np.zeros(3), cov)
            z[2] = (z[2] + math.pi) % (2 * math.pi) - math.pi
            if wrap_offsets:
                z[2] += 2.0 * math.pi * int(rng.integers(-2, 3))
            out.append(Meas(t, "pose", z, cov=cov))
    return out


def random_pose_cov(rng: np.random.Generator) -> np.ndarray:
    """A correlated pose covariance: sigmas 1-5 cm and 0.01-0.1 rad, random correlations."""
    a = rng.normal(size=(3, 3))
    c = a @ a.T + 0.5 * np.eye(3)
    d = np.sqrt(np.diag(c))
    sig = np.array([rng.uniform(0.01, 0.05), rng.uniform(0.01, 0.05), rng.uniform(0.01, 0.1)])
    cov = c / np.outer(d, d) * np.outer(sig, sig)
    return 0.5 * (cov + cov.T)


def arrival_order(rng: np.random.Generator, n: int, max_delay: float) -> list[int]:
    """A permutation of ``range(n)`` (index 0 first) where each index arrives up to ``max_delay``
    positions late."""
    keys = [(0.0 if i == 0 else i + float(rng.uniform(0.0, max_delay)), i) for i in range(n)]
    return [i for _, i in sorted(keys)]


def run_out_of_order(sm: Smoother, meas: list[Meas], order: list[int]) -> tuple[list[int], list[Belief]]:
    """Feed ``meas`` in ``order``; return the accepted indices (in arrival order) and the beliefs."""
    accepted, beliefs = [], []
    for i in order:
        before = sm.latest
        try:
            beliefs.append(feed(sm, meas[i]))
        except TooOldError:
            assert sm.latest is before
            continue
        accepted.append(i)
    return accepted, beliefs


def in_order(accepted: list[int], meas: list[Meas]) -> list[int]:
    """What in-order arrival of the accepted measurements is: by time, ties in arrival order."""
    rank = {i: r for r, i in enumerate(accepted)}
    return sorted(accepted, key=lambda i: (meas[i].t, rank[i]))


def assert_full_match(a: Belief, b: Belief, atol: float = 1e-9) -> None:
    """Same time, same state size, mean and covariance (4-state and full) to ``atol``."""
    assert a.t == b.t and a.pose_tracking == b.pose_tracking
    np.testing.assert_allclose(a.mean, b.mean, rtol=0.0, atol=atol)
    np.testing.assert_allclose(a.cov, b.cov, rtol=0.0, atol=atol)
    if a.full_mean is not None and b.full_mean is not None:
        np.testing.assert_allclose(a.full_mean, b.full_mean, rtol=0.0, atol=atol)
        np.testing.assert_allclose(a.full_cov, b.full_cov, rtol=0.0, atol=atol)  # type: ignore[arg-type]
    assert abs(a.prev_heading_rad - b.prev_heading_rad) < 1e-6
