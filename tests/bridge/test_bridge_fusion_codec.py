"""The fusion-outcome codec (``robot/{id}/fusion``): bit-exact round trips of random outcomes (non-finite
registration floats included) and of a real registration-on ``PlanningSession.fuse``; rejections with
their reason. The random-mutation fuzz of the key is in ``test_bridge_codecs_malformed``."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from bridge_strategies import same_bits
from hypothesis import given, settings
from hypothesis import strategies as st

from bridge.errors import CodecError
from bridge.wire.fusion import FusionMsg, decode_fusion, dropped_msg, encode_fusion, fusion_msg
from mapping.geometry import planar_T
from mapping.registration import RegistrationResult
from mapping.voxel_map import IntegrateStats
from planner.map_frame import FusionOutcome

SETTINGS = settings(max_examples=200, deadline=None)
FINITE = st.floats(allow_nan=False, allow_infinity=False, width=64, min_value=-1e6, max_value=1e6)
ANY_FLOAT = FINITE | st.sampled_from([math.nan, math.inf, -math.inf, -0.0])
COUNTS = st.integers(0, 10**9)


@st.composite
def registrations(draw: st.DrawFn) -> RegistrationResult:
    reason = draw(st.sampled_from(["", "no_surface", "too_few_points", "jump", "no_convergence"]))
    return RegistrationResult(
        pose=np.array(draw(st.lists(ANY_FLOAT, min_size=3, max_size=3))),
        cov=np.array(draw(st.lists(ANY_FLOAT, min_size=9, max_size=9))).reshape(3, 3),
        fitness=draw(ANY_FLOAT),
        inlier_rmse_m=draw(ANY_FLOAT),
        iterations=draw(COUNTS),
        time_ms=draw(ANY_FLOAT),
        n_source=draw(COUNTS),
        n_target=draw(COUNTS),
        reason=reason,
        mahalanobis=draw(ANY_FLOAT),
        conditioning=draw(ANY_FLOAT),
    )


@st.composite
def fusion_msgs(draw: st.DrawFn) -> FusionMsg:
    robot = draw(st.sampled_from(["r0", "ep3_ab12", "robot.7"]))
    seq, t = draw(st.integers(-(2**63), 2**63 - 1)), draw(FINITE)
    if draw(st.booleans()):
        return dropped_msg(robot, seq, t, draw(st.sampled_from(["no_belief", "fuse_failed"])), "p1")
    x, y = draw(FINITE), draw(FINITE)
    T = planar_T(x, y, draw(st.floats(-10.0, 10.0)))
    stats = IntegrateStats(*draw(st.lists(COUNTS, min_size=6, max_size=6))) if draw(st.booleans()) else None
    reg = draw(registrations()) if draw(st.booleans()) else None
    status = draw(st.sampled_from(["none", "confirmed", "unconfirmed"]))
    pose_seq = None if status == "none" else draw(st.integers(0, 2**40))
    outcome = FusionOutcome(stats=stats, T_world_map=T, registration=reg)
    return fusion_msg(robot, seq, t, outcome, status, pose_seq, draw(st.sampled_from(["", "p0"])))


def assert_registrations_identical(a: RegistrationResult | None, b: RegistrationResult | None) -> None:
    assert (a is None) == (b is None)
    if a is None or b is None:
        return
    for name in ("pose", "cov", "fitness", "inlier_rmse_m", "time_ms", "mahalanobis", "conditioning"):
        assert same_bits(getattr(a, name), getattr(b, name)), name
    for name in ("iterations", "n_source", "n_target", "reason", "accepted"):
        assert getattr(a, name) == getattr(b, name), name


def assert_outcomes_identical(a: FusionOutcome | None, b: FusionOutcome | None) -> None:
    assert (a is None) == (b is None)
    if a is None or b is None:
        return
    assert a.stats == b.stats and a.fused == b.fused
    assert same_bits(a.T_world_map, b.T_world_map)
    assert_registrations_identical(a.registration, b.registration)
    assert a.to_record() == b.to_record()


@SETTINGS
@given(fusion_msgs())
def test_fusion_outcome_round_trip_is_bit_exact(msg: FusionMsg) -> None:
    back = decode_fusion(encode_fusion(msg))
    assert (back.robot_id, back.seq, back.pose_status, back.pose_seq, back.dropped, back.source) == (
        msg.robot_id,
        msg.seq,
        msg.pose_status,
        msg.pose_seq,
        msg.dropped,
        msg.source,
    )
    assert same_bits(back.t, msg.t) and back.fused == msg.fused
    assert_outcomes_identical(back.outcome(), msg.outcome())
    obj = json.loads(encode_fusion(msg))
    assert obj["map_pose"] == msg.map_pose() and obj["fused"] == msg.fused


def test_a_real_registration_round_trips_to_the_same_outcome() -> None:
    from estimator.belief import Belief
    from mapping import MapConfig
    from mapping.camera import Camera
    from mapping.registration import RegistrationConfig
    from mua_bench.scenes import bunny_scene, render_depth
    from planner import PlannerConfig, PlanningSession

    scene, cam = bunny_scene(), Camera()
    session = PlanningSession(MapConfig(), PlannerConfig(n_samples=10), RegistrationConfig(mode="on"))
    belief = Belief(t=1.0, mean=np.array([0.3, -0.2, 0.5, 0.0]), cov=np.eye(4) * 1e-4, q_c=0.01)
    T_world_true = planar_T(0.32, -0.21, 0.03)  # a little off the belief: registration has work to do
    outcomes = []
    for k, az in enumerate((0.0, 0.5, 1.0)):
        T_obj_cam = planar_T(1.7 * np.cos(az), 1.7 * np.sin(az), az + np.pi) @ cam.T_base_cam
        out = session.fuse(render_depth(scene, cam, T_obj_cam), cam.K, T_world_true @ T_obj_cam, belief)
        posed = out.pose_measurement is not None
        msg = fusion_msg("r0", k, 1.0, out, "confirmed" if posed else "none", k if posed else None, "p0")
        back = decode_fusion(encode_fusion(msg)).outcome()
        assert_outcomes_identical(back, out)
        outcomes.append(out)
    assert outcomes[0].registration is not None and outcomes[0].registration.reason == "no_surface"
    assert any(o.registration is not None and o.registration.accepted for o in outcomes[1:])


def _valid() -> dict[str, Any]:
    reg = RegistrationResult(np.zeros(3), np.eye(3) * 1e-4, 0.9, 0.004, 7, 3.5, 900, 800)
    out = FusionOutcome(IntegrateStats(1, 2, 3, 4, 5, 6), planar_T(0.1, 0.2, 0.3), reg)
    return json.loads(encode_fusion(fusion_msg("r0", 4, 2.0, out, "confirmed", 3, "p0")))


def _with(**changes: Any) -> bytes:
    obj = _valid()
    for path, value in changes.items():
        where = obj
        *head, last = path.split("__")
        for k in head:
            where = where[k]
        where[last] = value
    return json.dumps(obj).encode()


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (_with(fused=False), "bad_value"),  # stats given
        (_with(map_pose=[0.1, 0.2, 0.31]), "bad_value"),  # disagrees with T_world_map
        (_with(map_pose=None), "bad_value"),
        (_with(T_world_map=np.diag([2.0, 1, 1, 1]).tolist()), "bad_value"),  # not rigid
        (_with(T_world_map=[[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "bad_shape"),
        (_with(pose_status="rejected"), "bad_value"),
        (_with(pose_seq=None), "bad_value"),  # confirmed without the pose's seq
        (_with(dropped="no_belief"), "bad_value"),  # a dropped frame with a pose
        (_with(registration__accepted=False), "bad_value"),  # accepted but no reason
        (_with(registration__cov=[[0.0] * 3] * 2), "bad_shape"),
        (_with(registration__fitness="high"), "bad_type"),
        (_with(registration__iterations=-1), "out_of_range"),
        (_with(stats__points_used=1.5), "bad_type"),
        (_with(robot_id="a/b"), "bad_key"),
        (_with(kind="belief_msg"), "bad_type"),
        (_with(seq=2**63), "out_of_range"),
    ],
)
def test_fusion_rejections_name_their_reason(payload: bytes, reason: str) -> None:
    with pytest.raises(CodecError) as e:
        decode_fusion(payload)
    assert e.value.reason == reason and "\n" not in str(e.value)


def test_the_encoder_refuses_what_the_decoder_would() -> None:
    T = planar_T(0.0, 0.0, 0.0)
    with pytest.raises(CodecError):
        encode_fusion(FusionMsg("r0", 0, 1.0, T, pose_status="confirmed"))  # no pose_seq
    with pytest.raises(CodecError):
        encode_fusion(FusionMsg("r0", 0, 1.0, None))  # neither a pose nor a drop reason
    with pytest.raises(CodecError):
        encode_fusion(FusionMsg("r0", 0, math.nan, T))
