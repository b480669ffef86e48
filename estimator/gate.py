"""The 4-state Kalman step that carries a belief through fixes not yet given to the smoother.

A backlog of one target's fixes is fused in one smoother update (``Smoother.update_many``), but each
fix must still be checked (``estimator.track.Track.check``, the chi-square gate) against the belief
after the fixes before it. For in-order position fixes on the linear WNOA model the smoother's latest
marginal *is* the Kalman filter's, so the gate carries its own mean and covariance forward from the
last exact belief with this step instead of asking the smoother for a 4x4 marginal after every fix.
The same step gives the nominal-heading chain (``heading_before`` of each fix) that one update per
fix would have recorded. Pose tracking and robust losses are not linear: their fixes are never
batched.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from estimator.belief import Belief, heading_from_velocity
from estimator.measurements import Fix
from estimator.motion import propagate


def filter_fix(
    mean: np.ndarray, cov: np.ndarray, dt_s: float, fix: Fix, q_c: float
) -> tuple[np.ndarray, np.ndarray]:
    """Predict ``(mean (4,), cov (4, 4))`` over ``dt_s >= 0`` and apply ``fix`` (``H = [I 0]``)."""
    m, P = (mean, cov) if dt_s == 0.0 else propagate(mean, cov, dt_s, q_c)
    R = fix.sigma_m**2 * np.eye(2) if fix.cov is None else fix.cov
    S = P[:2, :2] + R
    # 2x2 inverse in closed form: LAPACK's threaded solve stalls for ms when the cores are busy
    S_inv = np.array([[S[1, 1], -S[0, 1]], [-S[1, 0], S[0, 0]]]) / (S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0])
    K = P[:, :2] @ S_inv
    new_cov = P - K @ S @ K.T
    return m + K @ (np.asarray(fix.xy, dtype=float) - m[:2]), 0.5 * (new_cov + new_cov.T)


def carried(belief: Belief, t_s: float, fix: Fix) -> Belief:
    """``belief`` (4-state, at ``t <= t_s``) after the fix at ``t_s``: the gate's belief of the next fix.

    Its ``prev_heading_rad`` is ``belief``'s nominal heading, as the smoother records it."""
    mean, cov = filter_fix(belief.mean, belief.cov, t_s - belief.t, fix, belief.q_c)
    return Belief(
        t=t_s,
        mean=mean,
        cov=cov,
        q_c=belief.q_c,
        prev_heading_rad=belief.heading_rad,
        min_speed_mps=belief.min_speed_mps,
        backend=belief.backend,
    )


def heading_chain(belief: Belief, fixes: list[tuple[float, Fix]]) -> list[float]:
    """The nominal heading before each of ``fixes`` (in time order, after ``belief``), as one smoother
    update per fix would record it (the heading of the belief returned before that fix)."""
    out: list[float] = []
    mean, cov, t, heading = belief.mean, belief.cov, belief.t, belief.heading_rad
    for t_s, fix in fixes:
        out.append(heading)
        mean, cov = filter_fix(mean, cov, t_s - t, fix, belief.q_c)
        t = t_s
        heading = float(heading_from_velocity(mean[2], mean[3], heading, belief.min_speed_mps))
    return out


def new_time_chunks(entries: Sequence[Any], t_latest: float, max_new: int) -> list[list[Any]]:
    """``entries`` (each with ``.t``, in time order after ``t_latest``) cut so that no chunk adds more
    than ``max_new`` new times: a fixed-lag update may only marginalize states it did not just add."""
    chunks: list[list[Any]] = [[]]
    t, n_new = t_latest, 0
    for e in entries:
        if e.t > t:
            if n_new == max_new:
                chunks.append([])
                n_new = 0
            n_new, t = n_new + 1, e.t
        chunks[-1].append(e)
    return chunks
