"""Belief.predict turns the anchor's translation with the mean yaw rate, as the smoother's transition
does between states (``anchor_turns``); without it the anchor is held."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator import Smoother, SmootherConfig
from estimator.belief import Belief


def _tracked(anchor_turns: bool, omega: float = 0.2) -> Belief:
    fm = np.array([1.0, 2.0, 0.5, 0.0, 0.3, omega, 0.15, 0.0, 0.1])
    fc = np.eye(9) * 1e-4
    return Belief(
        t=0.0, mean=fm[:4], cov=fc[:4, :4], q_c=0.01, full_mean=fm, full_cov=fc, q_yaw=0.05,
        q_anchor=2e-4, q_anchor_yaw=1e-6, anchor_turns=anchor_turns,
    )  # fmt: skip


def test_the_anchor_turns_by_the_yaw_rate_over_the_prediction() -> None:
    p = _tracked(True).predict(1.0).full_mean
    assert p is not None
    assert p[6:8] == pytest.approx([0.15 * math.cos(0.2), 0.15 * math.sin(0.2)], abs=1e-12)
    assert p[8] == pytest.approx(0.1) and p[4] == pytest.approx(0.5) and p[0] == pytest.approx(1.5)


def test_without_anchor_turns_the_anchor_is_held() -> None:
    p = _tracked(False).predict(1.0).full_mean
    assert p is not None and p[6:9] == pytest.approx([0.15, 0.0, 0.1], abs=1e-12)


def test_the_flag_survives_to_dict_and_a_bad_value_is_refused() -> None:
    b = _tracked(True)
    assert Belief.from_dict(b.to_dict()).anchor_turns is True
    d = b.to_dict()
    del d["anchor_turns"]
    assert Belief.from_dict(d).anchor_turns is False  # written before the flag existed
    with pytest.raises(Exception, match="anchor_turns"):
        Belief(**{**b.to_dict(), "anchor_turns": "yes"})


@pytest.mark.parametrize("turns", [True, False])
def test_the_smoother_predicts_with_its_own_transition(turns: bool) -> None:
    """A fix so uncertain it carries no information leaves the smoother at its prior: the belief's
    prediction to that time must be the same state."""
    cfg = SmootherConfig(backend="kalman", anchor_turns=turns, lateral_sigma_mps=0.0)  # transition only
    sm = Smoother(cfg)
    for k in range(6):
        t = float(k)
        sm.update(t, [0.5 * math.sin(0.2 * t) / 0.2, 0.5 * (1 - math.cos(0.2 * t)) / 0.2])
        pose = (0.1 + math.sin(0.2 * t) * 2.5, 2.55 - math.cos(0.2 * t) * 2.5, 0.2 * t + 0.3)
        sm.update_pose(t, pose, np.diag([1e-6, 1e-6, 1e-6]))
    b = sm.latest
    assert b is not None
    assert b.anchor_turns is turns
    predicted = b.predict(6.0)
    sm.update(6.0, [0.0, 0.0], sigma=1e6)
    after = sm.latest
    assert predicted.full_mean is not None and after.full_mean is not None
    np.testing.assert_allclose(predicted.full_mean[4:], after.full_mean[4:], atol=1e-6)
