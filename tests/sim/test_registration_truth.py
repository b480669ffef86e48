"""Registration scored against the simulator's true map pose (sim.registration_truth)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from mapping.geometry import planar_T
from sim.registration_truth import MapTruth, outcome_counts


def _outcome(pose: tuple[float, float, float], *, fused: bool = True, reason: str = "") -> SimpleNamespace:
    reg = SimpleNamespace(pose=np.array(pose), reason=reason, accepted=not reason)
    return SimpleNamespace(registration=reg, fused=fused, T_world_map=planar_T(*pose))


def test_the_first_fused_frame_fixes_the_anchor_and_later_fits_are_scored_against_it() -> None:
    truth = MapTruth()
    # The map was fused 0.1 m and 20 deg off the object at t0: that offset is the anchor.
    first = _outcome((1.1, 2.0, math.radians(20.0)), reason="no_surface")
    assert truth.score(first, planar_T(1.0, 2.0, 0.0)) is None and truth.anchor is not None
    # The object drove 1 m along x and turned 90 deg: the true map pose turned the offset with it.
    T_obj = planar_T(2.0, 2.0, math.radians(90.0))
    true_map = T_obj @ truth.anchor
    x, y, yaw = true_map[0, 3], true_map[1, 3], math.atan2(true_map[1, 0], true_map[0, 0])
    assert (x, y) == pytest.approx((2.0, 2.1)) and math.degrees(yaw) == pytest.approx(110.0)
    exact = truth.score(_outcome((x, y, yaw)), T_obj)
    assert exact == {
        "position_m": pytest.approx(0.0, abs=1e-12),
        "yaw_deg": pytest.approx(0.0, abs=1e-9),
        "correct": True,
    }
    off = truth.score(_outcome((x + 0.03, y, yaw)), T_obj)
    assert off is not None and off["position_m"] == pytest.approx(0.03) and not off["correct"]
    turned = truth.score(_outcome((x, y, yaw + math.radians(3.0)), reason="poor_fit"), T_obj)
    assert turned is not None and turned["yaw_deg"] == pytest.approx(3.0) and not turned["correct"]


def test_unfitted_refusals_and_an_unfused_first_frame_are_not_scored() -> None:
    truth = MapTruth()
    assert truth.score(_outcome((0.0, 0.0, 0.0), fused=False, reason="no_surface"), planar_T(0, 0, 0)) is None
    assert truth.anchor is None  # a frame that was not fused does not anchor the map
    assert truth.score(None, planar_T(0, 0, 0)) is None
    truth.score(_outcome((0.0, 0.0, 0.0), reason="no_surface"), planar_T(0, 0, 0))
    assert truth.score(_outcome((5.0, 0.0, 0.0), reason="too_few_points"), planar_T(0, 0, 0)) is None


def test_outcome_counts_split_accepted_and_refused_by_the_truth() -> None:
    its = [
        {"registration": {"accepted": True}, "registration_truth": {"correct": True}},
        {"registration": {"accepted": True}, "registration_truth": {"correct": False}},
        {"registration": {"accepted": False}, "registration_truth": {"correct": True}},
        {"registration": {"accepted": False}, "registration_truth": {"correct": False}},
        {"registration": {"accepted": False}, "registration_truth": {"correct": False}},
        {"registration": None},
    ]
    assert outcome_counts(its) == {
        "accepted_correct": 1,
        "accepted_wrong": 1,
        "refused_correct": 1,
        "refused_wrong": 2,
    }
