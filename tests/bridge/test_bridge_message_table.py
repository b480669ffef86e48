"""The message table (``bridge.wire.messages``) drives these tests: every codec of every row round-trips
to the same bytes and refuses malformed input with ``CodecError`` only; the access control lets exactly
the row's producers send on its key (and its queriers query it); the recorder has a converter for
exactly the recorded rows. A new row without a codec, a sample here, an ACL entry or a converter fails."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from bridge_strategies import belief_msgs, beliefs, depth_frames, plan_requests, plan_results, positions
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_bridge_fusion_codec import fusion_msgs

from bridge.errors import CodecError
from bridge.tools import record
from bridge.tools.acl import access_control
from bridge.wire.messages import EVERY, MESSAGES, ROLES, Codec, Message
from bridge.wire.plans import PlanLog
from bridge.wire.pose import PoseMsg
from mapping.geometry import planar_T

CODECS = [(m, c) for m in MESSAGES for c in m.codecs]
IDS = [f"{m.name}/{c.name}" for m, c in CODECS]
_POSE = PoseMsg(t=4.0, x=2.05, y=-1.0, yaw=0.1, cov=(0.01, 0.0, 0.0, 0.01, 0.0, 0.004), source="p0", seq=3)
_T = planar_T(1.0, -2.0, 0.3)
_K = np.array([[277.19, 0.0, 160.0], [0.0, 277.19, 119.0], [0.0, 0.0, 1.0]])


def _one(x: Any) -> tuple[Any, ...]:
    return (x,)


def _same(x: Any) -> tuple[Any, ...]:
    return tuple(x)


def _log(req: Any) -> tuple[Any, ...]:
    return (PlanLog(frames=3, request=req, episode_id="ep-1", best_index=2, base_pose=(0.5, -1.0, 1.2),
                    expected_score=12.5, degraded=False),)  # fmt: skip


#: per codec: a strategy for the arguments of ``encode``, and how a decoded value gives them again
#: (None: the decoded form is not the encoder's input; decoding is checked, not the re-encoding)
SAMPLES: dict[str, tuple[st.SearchStrategy[tuple[Any, ...]], Callable[[Any], tuple[Any, ...]] | None]] = {
    "position/json": (positions().map(_one), _one),
    "position/cdr": (positions(with_optional=False).map(_one), _one),
    "pose/json": (st.just((_POSE,)), _one),
    "pose/cdr": (st.just((_POSE,)), _one),
    "belief/json": (belief_msgs().map(_one), _one),
    "belief_at/reply": (beliefs().map(_one), _one),
    "belief_at/error": (st.just(("time_order: before the window",)), _one),
    "odom/cdr": (beliefs().map(_one), None),
    "depth/binary": (depth_frames().map(_one), _one),
    "depth_image/cdr": (
        st.just((2.5, np.full((4, 6), 1.25, dtype=np.float32), "32FC1", "camera")),
        lambda d: (d[0], d[1], "32FC1", d[2]),
    ),
    "depth_camera_info/cdr": (
        st.just((2.5, _K, 320, 240, "camera")),
        lambda d: (d[0], d[1], d[2][1], d[2][0], d[3]),
    ),
    "depth_camera_pose/cdr": (st.just((2.5, _T, "world")), _same),
    "plan/request": (plan_requests().map(lambda r: (r, "ep-1")), _same),
    "plan/reply": (plan_results().map(_one), _one),
    "plan/error": (st.just(("no_belief: nothing from the estimator",)), _one),
    "fusion/json": (fusion_msgs().map(_one), _one),
    "view/cdr": (st.just((3.0, _T, "world")), _same),
    "goal/cdr": (st.just((3.0, _T, "world")), _same),
    "map/cdr": (
        st.just((3.0, np.array([[0.1, 0.2, 0.3], [0.0, -0.5, 1.0]]), np.array([2, 3], np.uint8), "object")),
        _same,
    ),
    "plan_log/json": (plan_requests().map(_log), _one),
}
SETTINGS = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def test_every_row_has_a_codec_or_a_reason_and_every_codec_a_sample() -> None:
    assert all(bool(m.codecs) != bool(m.no_codec) for m in MESSAGES), "a row needs codecs or no_codec"
    assert sorted(SAMPLES) == sorted(IDS)
    assert len({m.name for m in MESSAGES}) == len({m.key for m in MESSAGES}) == len(MESSAGES)


@pytest.mark.parametrize(("message", "codec"), CODECS, ids=IDS)
@SETTINGS
@given(data=st.data())
def test_every_codec_round_trips_to_the_same_bytes(
    message: Message, codec: Codec, data: st.DataObject
) -> None:
    strategy, again = SAMPLES[f"{message.name}/{codec.name}"]
    payload = codec.encode(*data.draw(strategy))
    decoded = codec.decode(payload)
    if again is None:
        return
    repeat = codec.encode(*again(decoded))
    if codec.name == "cdr" and "PoseStamped" in (message.ros_type or ""):
        # a rotation matrix through a quaternion is exact to rounding, not to the bit
        assert _close(codec.decode(repeat), decoded)
    else:
        assert repeat == payload


def _close(a: Any, b: Any) -> bool:
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, str):
        return a == b
    return bool(np.allclose(a, b, rtol=0.0, atol=1e-12))


@pytest.mark.parametrize(("message", "codec"), CODECS, ids=IDS)
@settings(max_examples=1, derandomize=True, database=None, deadline=None)
@given(data=st.data())
def test_every_decoder_refuses_malformed_input_with_a_codec_error(
    message: Message, codec: Codec, data: st.DataObject
) -> None:
    """Truncations, flipped bits, garbage: a ``CodecError`` or a valid value, never
    another exception."""
    strategy, _ = SAMPLES[f"{message.name}/{codec.name}"]
    payload = codec.encode(*data.draw(strategy))
    rng = np.random.default_rng(7)
    bad: list[bytes] = [b"", b"\x00", b"{}", b"[]", b"null", b'{"v": 2}', b"\xff" * 8, rng.bytes(64)]
    cuts = sorted({1, 4, 8, len(payload) // 2, len(payload) - 1})
    bad += [payload[:n] for n in cuts if 0 < n < len(payload)]
    for _ in range(30):
        flipped = bytearray(payload)
        i = int(rng.integers(len(flipped)))
        flipped[i] ^= 1 << int(rng.integers(8))
        bad.append(bytes(flipped))
    for item in bad:
        try:
            codec.decode(item)
        except CodecError:
            pass


def _allowed(table: dict[str, Any], role: str, message: str, key: str) -> bool:
    import zenoh

    rules = {r["id"]: r for r in table["rules"]}
    for policy in table["policies"]:
        if role not in policy["subjects"]:
            continue
        for rule in (rules[r] for r in policy["rules"]):
            if "ingress" in rule["flows"] and message in rule["messages"]:
                if any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rule["key_exprs"]):
                    return True
    return False


@pytest.mark.parametrize("message", MESSAGES, ids=[m.name for m in MESSAGES])
def test_the_access_control_lets_exactly_the_producers_send_each_message(message: Message) -> None:
    table = access_control("mua")
    key = message.key_expr("mua/v1").replace("*", "x1")
    for role in ROLES:
        for kind in message.sends:
            assert _allowed(table, role, kind, key) == (role in message.producers), (role, kind, key)
        if message.queriers:
            assert _allowed(table, role, "query", key) == (role in message.queriers), (role, key)
        elif message.producers != EVERY:
            assert not _allowed(table, role, "query", key), (role, key)


def test_the_recorder_converts_exactly_the_recorded_messages() -> None:
    assert sorted(record.CONVERTERS) == sorted(m.name for m in MESSAGES if m.record)


def test_the_plan_log_codec_writes_the_bytes_recordings_hold() -> None:
    """``json.dumps`` of the log object as the planner wrote it before the codec existed."""
    import json

    from bridge.wire.plans import encode_plan_log, encode_plan_request
    from planner import PlanRequest

    req = PlanRequest(t_s=2.0, dt_s=1.0, robot_pose=(0.0, -1.7, 1.57), limits=(1.0, 1.6), rng_seed=4)
    for score, expected in ((3.25, 3.25), (float("nan"), None), (float("inf"), None)):
        old = {
            "v": 1,
            "kind": "plan_log",
            "frames": 2,
            "request": json.loads(encode_plan_request(req, "ep-9")),
            "best_index": 5,
            "base_pose": [0.5, -1.0, 1.25],
            "expected_score": expected,
            "degraded": False,
        }
        log = PlanLog(2, req, "ep-9", 5, (0.5, -1.0, 1.25), score, False)
        assert encode_plan_log(log) == json.dumps(old).encode()
