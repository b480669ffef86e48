"""The belief codec carries ``anchor_turns`` (optional: absent = held anchor) and refuses a non-bool."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bridge.wire.beliefs import decode_belief_single, encode_belief_single
from bridge.wire.fields import CodecError
from estimator.belief import Belief


def _tracked(turns: bool) -> Belief:
    fm = np.array([1.0, 2.0, 0.5, 0.0, 0.3, 0.2, 0.15, 0.0, 0.1])
    fc = np.eye(9) * 1e-4
    return Belief(
        t=3.0, mean=fm[:4], cov=fc[:4, :4], q_c=0.01, full_mean=fm, full_cov=fc, q_yaw=0.05,
        q_anchor=2e-4, q_anchor_yaw=1e-6, anchor_turns=turns,
    )  # fmt: skip


@pytest.mark.parametrize("turns", [True, False])
def test_round_trip_keeps_the_flag_and_the_prediction(turns: bool) -> None:
    b = decode_belief_single(encode_belief_single(_tracked(turns)))
    assert b.anchor_turns is turns
    p, q = b.predict(4.0), _tracked(turns).predict(4.0)
    assert p.full_mean is not None and q.full_mean is not None
    assert np.array_equal(p.full_mean, q.full_mean)


def test_a_belief_without_the_flag_decodes_with_a_held_anchor() -> None:
    obj = json.loads(encode_belief_single(_tracked(True)))
    del obj["anchor_turns"]
    assert decode_belief_single(json.dumps(obj).encode()).anchor_turns is False


def test_a_non_bool_flag_is_refused() -> None:
    obj = json.loads(encode_belief_single(_tracked(True)))
    obj["anchor_turns"] = 1
    with pytest.raises(CodecError) as exc:
        decode_belief_single(json.dumps(obj).encode())
    assert "anchor_turns" in str(exc.value)


def test_an_untracked_belief_may_not_carry_it() -> None:
    b = Belief(t=0.0, mean=np.zeros(4), cov=np.eye(4))
    obj = json.loads(encode_belief_single(b))
    obj["anchor_turns"] = True
    with pytest.raises(CodecError):
        decode_belief_single(json.dumps(obj).encode())
