"""Checks the estimator service makes before a fix may touch a smoother (pure functions, numpy only).

- ``check_noise_floor``: a sigma or covariance below the floor claims a precision no sensor has, and
  drives the GTSAM solve singular (sigma = 1e-200 made the smoother unusable); refused ``sigma_floor``.
- ``check_stamps``: every output carries the fix time in a ROS 2 stamp (int32 seconds); a time that does
  not fit is refused up front (``out_of_range``) instead of failing after the smoother moved.
- ``innovation``: the fix against the track's belief propagated to its time (forward with the WNOA
  prior; backward for a late fix, with the process noise added, which only widens the gate). Returns
  the squared Mahalanobis distance for the chi-square gate and whether the Kalman posterior of this fix
  is finite and in range (the dry run of the update).
- ``consistent``: whether fixes refused in a row agree with each other (each inside the gate of a fresh
  track started from the ones before it), so that they may restart the track.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bridge.errors import CodecError
from bridge.wire.fields import MAX_ABS_COORD_M
from bridge.wire.ros import stamp_from_seconds


@dataclass(frozen=True, eq=False)
class Fix:
    """A decoded, validated fix: time (s), position (2,), measurement covariance (2, 2)."""

    t: float
    z: np.ndarray
    R: np.ndarray
    sigma: float | None = None
    cov: np.ndarray | None = None


def chi2_threshold(p: float, dof: int = 2) -> float:
    """The ``p`` quantile of chi-square with 2 degrees of freedom (closed form: -2 ln(1 - p))."""
    if dof != 2:
        raise ValueError("only the 2-dof gate of planar fixes is needed here")
    if not 0.0 < p < 1.0:
        raise ValueError(f"gate probability must be in (0, 1), got {p!r}")
    return -2.0 * math.log1p(-p)


def measurement_cov(sigma: float | None, cov: np.ndarray | None, default_sigma: float) -> np.ndarray:
    """The (2, 2) covariance the smoother will use for a fix (``cov`` > ``sigma`` > the default)."""
    if cov is not None:
        c = np.asarray(cov, dtype=float)
        return 0.5 * (c + c.T)
    s = default_sigma if sigma is None else sigma
    return np.eye(2) * s * s


def check_noise_floor(R: np.ndarray, min_sigma_m: float) -> None:
    """``CodecError("sigma_floor")`` when the smallest standard deviation of ``R`` is below the floor."""
    a, b, c = float(R[0, 0]), 0.5 * float(R[0, 1] + R[1, 0]), float(R[1, 1])
    smallest = 0.5 * (a + c) - math.hypot(0.5 * (a - c), b)  # the smaller eigenvalue, closed form
    if not smallest >= min_sigma_m * min_sigma_m:
        shown = math.sqrt(smallest) if smallest > 0 else smallest
        raise CodecError(
            "sigma_floor", f"measurement sigma {shown:.3g} m is below the floor of {min_sigma_m:g} m"
        )


def check_stamps(*times_s: float) -> None:
    """``CodecError("out_of_range")`` unless every time fits a ROS 2 stamp (the Odometry output)."""
    for t in times_s:
        stamp_from_seconds(t)


def _propagate(mean: np.ndarray, cov: np.ndarray, dt: float, q_c: float) -> tuple[np.ndarray, np.ndarray]:
    """WNOA propagation over ``dt`` of either sign; backward adds Q(|dt|) too (a wider, safe gate)."""
    phi = np.eye(4)
    phi[0, 2] = phi[1, 3] = dt
    a = abs(dt)
    Q = np.zeros((4, 4))  # Q(|dt|) of the WNOA prior, written out (np.block is slow at this size)
    Q[0, 0] = Q[1, 1] = a**3 / 3.0 * q_c
    Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = a**2 / 2.0 * q_c
    Q[2, 2] = Q[3, 3] = a * q_c
    P = phi @ cov @ phi.T + Q
    return phi @ mean, 0.5 * (P + P.T)


@dataclass(frozen=True)
class Innovation:
    d2: float  # squared Mahalanobis distance of the fix from the propagated belief
    posterior_ok: bool  # the Kalman update of this fix is finite and inside the coordinate range


def innovation(mean: np.ndarray, cov: np.ndarray, t_belief: float, q_c: float, fix: Fix) -> Innovation:
    """The fix against a belief ``(mean (4,), cov (4, 4))`` at ``t_belief``.

    Written out in floats (2x2 blocks): it runs for every fix, and numpy's per-call overhead on 4x4
    arrays would cost more than the arithmetic."""
    px, py, vx, vy = (float(v) for v in np.asarray(mean, dtype=float)[:4])
    C = np.asarray(cov, dtype=float)[:4, :4].tolist()
    dt = fix.t - t_belief
    a = abs(dt)
    q3, q2, q1 = a**3 / 3.0 * q_c, a**2 / 2.0 * q_c, a * q_c
    # P = Phi C Phi^T + Q(|dt|): position block pp, cross block pv (rows x, y; columns vx, vy), velocity vv
    pp = [
        [
            C[r][c] + dt * (C[r][c + 2] + C[r + 2][c]) + dt * dt * C[r + 2][c + 2] + (q3 if r == c else 0.0)
            for c in range(2)
        ]
        for r in range(2)
    ]
    pv = [[C[r][c + 2] + dt * C[r + 2][c + 2] + (q2 if r == c else 0.0) for c in range(2)] for r in range(2)]
    vv = [[C[r + 2][c + 2] + (q1 if r == c else 0.0) for c in range(2)] for r in range(2)]
    R = fix.R.tolist()
    s00, s01, s10, s11 = pp[0][0] + R[0][0], pp[0][1] + R[0][1], pp[1][0] + R[1][0], pp[1][1] + R[1][1]
    det = s00 * s11 - s01 * s10
    if not (math.isfinite(det) and det > 0.0):
        return Innovation(d2=math.inf, posterior_ok=False)
    i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
    n0, n1 = float(fix.z[0]) - (px + dt * vx), float(fix.z[1]) - (py + dt * vy)
    w0, w1 = i00 * n0 + i01 * n1, i10 * n0 + i11 * n1  # S^-1 nu
    d2 = n0 * w0 + n1 * w1
    # Posterior mean m + P H^T S^-1 nu and the diagonal of P - P H^T S^-1 H P (the dry run of the update)
    post = [
        px + dt * vx + pp[0][0] * w0 + pp[0][1] * w1,
        py + dt * vy + pp[1][0] * w0 + pp[1][1] * w1,
        vx + pv[0][0] * w0 + pv[1][0] * w1,
        vy + pv[0][1] * w0 + pv[1][1] * w1,
    ]
    cols = [(pp[0][0], pp[1][0]), (pp[0][1], pp[1][1]), (pv[0][0], pv[1][0]), (pv[0][1], pv[1][1])]
    prior_diag = [pp[0][0], pp[1][1], vv[0][0], vv[1][1]]
    diag = [
        d - (h0 * (i00 * h0 + i01 * h1) + h1 * (i10 * h0 + i11 * h1))
        for d, (h0, h1) in zip(prior_diag, cols, strict=True)
    ]
    ok = (
        all(math.isfinite(v) for v in (*post, *diag))
        and max(abs(post[0]), abs(post[1])) <= MAX_ABS_COORD_M
        and min(diag) >= -1e-9 * max(1.0, max(prior_diag))
    )
    return Innovation(d2=d2 if math.isfinite(d2) else math.inf, posterior_ok=ok)


def consistent(
    fixes: Sequence[Fix],
    *,
    q_c: float,
    init_pos_var: float,
    init_vel_var: float,
    threshold: float,
    max_gap_s: float,
) -> bool:
    """True if the fixes (in arrival order) move forward in time by at most ``max_gap_s`` each and every
    one lies inside the gate of a Kalman track started from the fixes before it."""
    if not fixes:
        return False
    first = fixes[0]
    mean = np.array([first.z[0], first.z[1], 0.0, 0.0])
    P = np.diag([init_pos_var, init_pos_var, init_vel_var, init_vel_var])
    t = first.t
    for k, f in enumerate(fixes):
        if k > 0 and not (t <= f.t <= t + max_gap_s):
            return False
        m, Pp = _propagate(mean, P, f.t - t, q_c)
        S = Pp[:2, :2] + f.R
        nu = f.z - m[:2]
        try:
            S_inv = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            return False
        if k > 0 and not float(nu @ S_inv @ nu) <= threshold:
            return False
        K = Pp[:, :2] @ S_inv
        mean, P, t = m + K @ nu, Pp - K @ S @ K.T, f.t
    return True
