"""Estimator track checkpoints: a round trip keeps fixes and seqs; torn, foreign, other-version and
other-config documents are refused with their reason."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest

from bridge.nodes.estimator_checkpoints import TrackCheckpointError, decode, encode
from bridge.nodes.estimator_checks import Fix
from bridge.nodes.estimator_tracks import Track
from estimator import SmootherConfig, make_smoother


def _track() -> Track:
    cfg = SmootherConfig()
    tr = Track(
        target_id="drone",
        smoother=make_smoother(cfg),
        publisher_belief=None,
        publisher_odom=None,
        last_active=0.0,
        seq=3,
    )
    for k in range(3):
        tr.recent.append(Fix(t=0.1 * k, z=np.array([0.05 * k, 0.0]), R=0.01 * np.eye(2), sigma=0.1))
        tr.seqs.observe("zid/1", k)
    tr.seqs.observe("zid/1", 5)  # a hole at 3, 4
    return tr


def test_round_trip_keeps_the_fixes_and_the_seqs() -> None:
    (doc,) = decode(encode([_track()], SmootherConfig()), SmootherConfig())
    assert doc["target_id"] == "drone" and doc["seq"] == 3 and len(doc["fixes"]) == 3
    assert doc["sources"] == {"zid/1": [5, [3, 4]]}


def test_refusals() -> None:
    data = encode([_track()], SmootherConfig())
    with pytest.raises(TrackCheckpointError) as err:
        decode(data[: len(data) // 2], SmootherConfig())
    assert err.value.reason == "torn"
    with pytest.raises(TrackCheckpointError) as err:
        decode(data, dataclasses.replace(SmootherConfig(), q_c=0.5))
    assert err.value.reason == "config"
    raw = data.partition(b"\n")[2]
    for field, reason in (("format", "foreign"), ("version", "version")):
        body = json.loads(raw)
        body[field] = "x"
        raw2 = json.dumps(body).encode()
        with pytest.raises(TrackCheckpointError) as err:
            decode(hashlib.sha256(raw2).hexdigest().encode() + b"\n" + raw2, SmootherConfig())
        assert err.value.reason == reason
