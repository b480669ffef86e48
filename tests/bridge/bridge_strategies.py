"""Hypothesis strategies for wire messages (valid ones; the malformed tests mutate them)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from bridge.wire.codecs import BeliefMsg, PositionMsg
from estimator.belief import Belief
from sim.ports import DepthFrame, PlanRequest

IDS = st.text(
    alphabet="abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.-", min_size=1, max_size=24
)
TIMES = st.floats(min_value=-1e9, max_value=1e9, allow_nan=False, allow_infinity=False)
COORDS = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
SIGMAS = st.floats(min_value=1e-9, max_value=1e3, allow_nan=False, allow_infinity=False)
POLICIES = st.sampled_from(["mc", "mean", "nonpredictive", "tracking", "random"])


def same_bits(a: object, b: object) -> bool:
    """Bit-exact equality of floats or float arrays (distinguishes -0.0 from 0.0)."""
    return np.asarray(a, dtype=float).tobytes() == np.asarray(b, dtype=float).tobytes()


@st.composite
def position_covs(draw: st.DrawFn) -> tuple[float, float, float]:
    """``(xx, xy, yy)`` of a positive definite 2x2 covariance (|correlation| <= 0.99, so the determinant
    stays clearly positive after rounding)."""
    variances = st.floats(min_value=1e-9, max_value=1e3, allow_nan=False, allow_infinity=False)
    xx, yy = draw(variances), draw(variances)
    rho = draw(st.floats(min_value=-0.99, max_value=0.99))
    return xx, rho * (xx * yy) ** 0.5, yy


@st.composite
def positions(draw: st.DrawFn, with_optional: bool = True) -> PositionMsg:
    return PositionMsg(
        t=draw(TIMES),
        x=draw(COORDS),
        y=draw(COORDS),
        sigma=draw(st.none() | SIGMAS) if with_optional else None,
        seq=draw(st.none() | st.integers(0, 2**63 - 1)) if with_optional else None,
        frame=draw(st.sampled_from(["world", "map", "odom"])),
        cov=draw(st.none() | position_covs()) if with_optional else None,
    )


@st.composite
def covariances(draw: st.DrawFn) -> np.ndarray:
    entries = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
    A = np.array(draw(st.lists(entries, min_size=16, max_size=16))).reshape(4, 4)
    M = A @ A.T
    return 0.5 * (M + M.T)  # exactly symmetric


@st.composite
def beliefs(draw: st.DrawFn) -> Belief:
    return Belief(
        t=draw(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)),
        mean=np.array(draw(st.lists(COORDS, min_size=4, max_size=4))),
        cov=draw(covariances()),
        q_c=draw(st.floats(min_value=0.0, max_value=10.0)),
        prev_heading_rad=draw(st.floats(min_value=-math.pi, max_value=math.pi)),
        min_speed_mps=draw(st.floats(min_value=0.0, max_value=1.0)),
        backend=draw(st.sampled_from(["isam2", "batch", "kalman", ""])),
    )


@st.composite
def belief_msgs(draw: st.DrawFn) -> BeliefMsg:
    current = draw(beliefs())
    predicted = current.predict(current.t + draw(st.floats(min_value=0.0, max_value=10.0)))
    return BeliefMsg(
        current=current,
        predicted=predicted,
        seq=draw(st.integers(0, 2**40)),
        backend=current.backend,
        target_id=draw(IDS),
    )


@st.composite
def rigid_transforms(draw: st.DrawFn) -> np.ndarray:
    rotvec = draw(st.lists(st.floats(min_value=-3.0, max_value=3.0), min_size=3, max_size=3))
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = draw(st.lists(st.floats(min_value=-100.0, max_value=100.0), min_size=3, max_size=3))
    return T


@st.composite
def depth_frames(draw: st.DrawFn) -> DepthFrame:
    h, w = draw(st.integers(1, 12)), draw(st.integers(1, 12))
    pixel = st.floats(min_value=0.0, max_value=1e4, width=32) | st.sampled_from([float("nan"), float("inf")])
    depth = np.array(draw(st.lists(pixel, min_size=h * w, max_size=h * w)), dtype=np.float32).reshape(h, w)
    fx, fy = draw(st.floats(1.0, 2000.0)), draw(st.floats(1.0, 2000.0))
    K = np.array(
        [
            [fx, draw(st.floats(-1.0, 1.0)), draw(st.floats(0.0, float(w)))],  # principal point in the image
            [0.0, fy, draw(st.floats(0.0, float(h)))],
            [0.0, 0.0, 1.0],
        ]
    )
    return DepthFrame(
        t_s=draw(TIMES),
        depth_m=depth,
        K=K,
        T_world_cam=draw(rigid_transforms()),
        seq=draw(st.integers(0, 2**63 - 1)),
    )


@st.composite
def plan_requests(draw: st.DrawFn) -> PlanRequest:
    return PlanRequest(
        t_s=draw(TIMES),
        dt_s=draw(st.floats(min_value=1e-6, max_value=1e3)),
        robot_pose=(draw(COORDS), draw(COORDS), draw(st.floats(-10.0, 10.0))),
        limits=(draw(st.floats(0.0, 100.0)), draw(st.floats(0.0, 100.0))),
        rng_seed=draw(st.integers(0, 2**64 - 1)),
        iteration=draw(st.integers(0, 10**6)),
        policy=draw(st.none() | POLICIES),
    )


@st.composite
def plan_results(draw: st.DrawFn) -> Any:
    from planner import Candidate, PlanResult

    score = st.floats(allow_nan=True, allow_infinity=True)

    def candidate() -> Candidate:
        return Candidate(
            base_pose=(draw(COORDS), draw(COORDS), draw(st.floats(-4.0, 4.0))),
            T_world_cam=draw(rigid_transforms()),
            feasible=draw(st.booleans()),
            score=draw(score),
        )

    cands = tuple(candidate() for _ in range(draw(st.integers(1, 6))))
    stages = ["candidates", "clustering", "ellipsoids", "scoring", "total"]
    return PlanResult(
        best=candidate(),
        best_index=draw(st.integers(-1, len(cands) - 1)),
        expected_score=draw(score),
        candidates=cands,
        timing_ms={s: draw(st.floats(0.0, 1e4)) for s in stages},
        degraded=draw(st.booleans()),
        degraded_reason=draw(st.text(max_size=40)),
        policy=draw(POLICIES),
        n_samples=draw(st.integers(1, 1000)),
        samples=np.array(draw(st.lists(st.tuples(COORDS, COORDS, COORDS), max_size=5)), dtype=float).reshape(
            -1, 3
        ),
    )
