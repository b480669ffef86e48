"""With no pose measurement the smoother is the paper's 4-state estimator, bit for bit.

``data/reference_4state.json`` was recorded by ``data/make_reference.py`` with the smoother as it was
before pose tracking and out-of-order insertion existed; every float (current belief, one-step
prediction, heading chain, Monte Carlo samples and their headings) must come back bit-identical.
``sample_map_poses`` before any pose measurement must be the same draws as ``sample`` + headings.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from estimator import SmootherConfig, make_smoother

DATA = json.loads((Path(__file__).parent / "data" / "reference_4state.json").read_text())


def unhex(a: Any) -> Any:
    return [unhex(x) for x in a] if isinstance(a, list) else float.fromhex(a)


def same_bits(actual: Any, expected_hex: Any) -> bool:
    exp = np.asarray(unhex(expected_hex), dtype=float)
    act = np.asarray(actual, dtype=float)
    return act.shape == exp.shape and act.tobytes() == exp.tobytes()


@pytest.mark.parametrize("seq", DATA, ids=[f"{d['config']}" for d in DATA])
def test_fix_only_sequences_are_bit_identical_to_the_recorded_4_state_smoother(seq: dict[str, Any]) -> None:
    sm = make_smoother(SmootherConfig(**seq["config"]))
    for i, ((t, x, y, sigma, cov), exp) in enumerate(zip(seq["steps"], seq["expected"], strict=True)):
        b = sm.update(t, np.array([x, y]), sigma, cov=None if cov is None else np.array(cov))
        p = sm.predict(t + 1.0)
        assert not b.pose_tracking and b.full_mean is None
        assert same_bits(b.t, exp["t"]) and same_bits(b.mean, exp["mean"]) and same_bits(b.cov, exp["cov"])
        assert same_bits(b.prev_heading_rad, exp["prev_heading"]) and same_bits(b.heading_rad, exp["heading"])
        assert same_bits(p.mean, exp["pred_mean"]) and same_bits(p.cov, exp["pred_cov"])
        assert same_bits(p.heading_rad, exp["pred_heading"])
        samples = p.sample(np.random.default_rng(i), 8)
        assert same_bits(samples, exp["samples"])
        assert same_bits(p.sample_headings(samples), exp["sample_headings"])
        poses = p.sample_map_poses(8, np.random.default_rng(i))
        assert same_bits(poses[:, :2], [r[:2] for r in exp["samples"]])
        assert same_bits(poses[:, 2], exp["sample_headings"])
        # before pose tracking the object and map frames are the nominal one
        assert same_bits(b.map_pose(), [*exp["mean"][:2], exp["heading"]])
        assert np.array_equal(b.object_pose(), b.map_pose())
        assert np.array_equal(b.object_pose_cov(), b.map_pose_cov())
