"""The plan request's team and target, the plan reply's joint part: optional fields, absent from a
single-robot plan's bytes, strict when present."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bridge.errors import CodecError
from bridge.wire.plans import (
    JointInfo,
    decode_plan_reply,
    decode_plan_reply_joint,
    decode_plan_request,
    encode_plan_reply,
    encode_plan_request,
)
from planner import Candidate, PlanRequest, PlanResult

REQ = PlanRequest(t_s=1.0, dt_s=1.0, robot_pose=(0.0, 1.0, 0.5), limits=(1.0, 1.5), rng_seed=4)
CAND = Candidate((1.0, 2.0, 0.3), np.eye(4), True, 2.5)
RESULT = PlanResult(CAND, 0, 2.5, (CAND,), {"total": 1.0}, False, "", "mc", 40)


def test_a_single_robot_request_and_reply_carry_no_team_or_joint_field() -> None:
    assert set(json.loads(encode_plan_request(REQ, "r0"))) == {
        "v", "kind", "episode_id", "t_s", "dt_s", "robot_pose", "limits", "rng_seed", "iteration", "policy"
    }  # fmt: skip
    payload = encode_plan_reply(RESULT)
    assert "joint" not in json.loads(payload)
    assert decode_plan_reply_joint(payload)[1] is None


def test_team_target_and_joint_round_trip() -> None:
    req = PlanRequest(**{**REQ.__dict__, "team": ("r0", "r1"), "target_id": "whale"})
    back, episode = decode_plan_request(encode_plan_request(req, "r0"))
    assert back == req and episode == "r0"
    joint = JointInfo(("r0", "r1"), ("r1", "r0"), 1, 4.25, math.nan, ("r2",))
    result, got = decode_plan_reply_joint(encode_plan_reply(RESULT, joint))
    assert got is not None and got.team == joint.team and got.order == joint.order and got.rank == 1
    assert got.joint_score == 4.25 and math.isnan(got.single_score) and got.missing == ("r2",)
    assert result.best.base_pose == RESULT.best.base_pose
    assert decode_plan_reply(encode_plan_reply(RESULT, joint)).expected_score == 2.5


@pytest.mark.parametrize(
    ("team", "match"),
    [
        (["r0"], "2..16"),
        (["r0", "r0"], "twice"),
        (["r0", "a/b"], "key chunk"),
        ("r0", "2..16"),
        (["r0", 3], "team robot id"),
    ],
)
def test_a_bad_team_is_refused(team: object, match: str) -> None:
    obj = json.loads(encode_plan_request(REQ, "r0"))
    obj["team"] = team
    with pytest.raises(CodecError, match=match):
        decode_plan_request(json.dumps(obj).encode())


def test_a_malformed_joint_part_refuses_the_reply() -> None:
    obj = json.loads(encode_plan_reply(RESULT, JointInfo(("r0", "r1"), ("r0", "r1"), 0, 1.0, 1.0)))
    obj["joint"]["rank"] = 99
    with pytest.raises(CodecError):
        decode_plan_reply(json.dumps(obj).encode())
    del obj["joint"]["rank"]
    with pytest.raises(CodecError, match="rank"):
        decode_plan_reply_joint(json.dumps(obj).encode())
