"""Estimator track checkpoints: a round trip keeps fixes and seqs; torn, foreign, other-version and
other-config documents are refused with their reason."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest

from bridge.nodes.estimator_checkpoints import TrackCheckpointError, _fix_of, decode, encode
from bridge.nodes.estimator_tracks import Target
from estimator import SmootherConfig
from estimator.measurements import Fix
from estimator.track import Stamped, Track


def _track() -> Target:
    track = Track(SmootherConfig())
    fixes = [Stamped(0.1 * k, Fix(xy=np.array([0.05 * k, 0.0]), sigma_m=0.1)) for k in range(3)]
    smoother, _ = track.fresh(fixes)
    track.restart(smoother, fixes)
    for k in range(3):
        track.seqs.observe("zid/1", k)
    track.seqs.observe("zid/1", 5)  # a hole at 3, 4
    return Target("drone", track, publisher_belief=None, publisher_odom=None, last_active=0.0, seq=3)


def test_round_trip_keeps_the_fixes_and_the_seqs() -> None:
    (doc,) = decode(encode([_track()], SmootherConfig()), SmootherConfig())
    assert doc["target_id"] == "drone" and doc["seq"] == 3 and len(doc["fixes"]) == 3
    assert doc["sources"] == {"zid/1": [5, [3, 4]]}
    back = [_fix_of(d) for d in doc["fixes"]]
    assert [m.t_s for m in back] == [0.0, 0.1, 0.2]
    assert np.array_equal(back[2].fix.xy, [0.1, 0.0])
    assert back[2].fix.sigma_m == 0.1 and back[2].fix.cov is None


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
