"""The belief codec carries ``consistency`` (optional: absent when the monitor is off) and refuses a
value that is not a monitor status."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bridge.wire.beliefs import decode_belief_single, encode_belief_single
from bridge.wire.fields import CodecError
from estimator.belief import Belief


def _belief(status: str) -> Belief:
    return Belief(t=2.0, mean=np.array([1.0, 2.0, 0.5, 0.0]), cov=np.eye(4) * 0.01, consistency=status)


@pytest.mark.parametrize("status", ["warming", "consistent", "high", "low"])
def test_round_trip_keeps_the_status(status: str) -> None:
    assert decode_belief_single(encode_belief_single(_belief(status))).consistency == status


def test_monitor_off_sends_no_field_and_decodes_to_empty() -> None:
    obj = json.loads(encode_belief_single(_belief("")))
    assert "consistency" not in obj
    assert decode_belief_single(json.dumps(obj).encode()).consistency == ""


@pytest.mark.parametrize("bad", ["bogus", 3, None])
def test_a_bad_status_is_refused(bad: object) -> None:
    obj = json.loads(encode_belief_single(_belief("high")))
    obj["consistency"] = bad
    with pytest.raises(CodecError):
        decode_belief_single(json.dumps(obj).encode())
