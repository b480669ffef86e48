"""Depth registration through Zenoh: estimator, planner and simulator as real processes on loopback,
``[registration] mode = "on"``. The planner service registers each frame to its map, publishes each
accepted registration on ``target/{id}/pose`` and asks for its next belief only once the estimator has
applied it, so the estimator sees the in-process sequence of measurements."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from system_stack import REGISTRATION_CONFIG, first_difference, in_process_run, network_log, read_run

pytestmark = [pytest.mark.system, pytest.mark.timeout(180)]

SEED = 0  # six of its seven frames register (the first has no surface to register to)
#: what only the fusing process knows: a remote planner's outcome does not come back to the simulator
PLANNER_SIDE = ("fused", "fused_map_pose", "registration")
SIM_SIDE_ITERATION = ("estimated_object_pose", "pose_error", "completeness_estimated", "completeness_aligned")
SIM_SIDE_RUN = (
    "completeness_estimated",
    "final_completeness_estimated",
    "mean_completeness_estimated",
    "completeness_aligned",
    "final_completeness_aligned",
    "mean_completeness_aligned",
    "position_error_m",
    "heading_error_deg",
)


def test_registration_on_through_zenoh_equals_in_process(services, probe_factory, tmp_path: Path) -> None:
    cfg = str(REGISTRATION_CONFIG)
    est = services.start_service("estimator", "estimator", "--node-id", "e0", "--config", cfg)
    e_ep = est.endpoints[0]
    plan = services.start_service("planner", "planner", "--connect", e_ep, "--node-id", "p0", "--config", cfg)
    p_ep = plan.endpoints[0]
    out = tmp_path / "out"
    sim = services.start_sim((e_ep, p_ep), cfg, "--seed", str(SEED), "--out", str(out))
    assert sim.wait(150) == 0, sim.log_text(4000)
    assert "registration=on" in plan.log_text(20000)

    net = network_log(out)
    assert not any(p["degraded"] or p["attempts"] > 1 for p in net["plans"])
    remote, local = read_run(out), in_process_run(REGISTRATION_CONFIG, seed=SEED)
    accepted = [it for it in local["iterations"] if (it.get("registration") or {}).get("accepted")]
    assert len(accepted) >= 3, "the reference episode must register frames for this test to mean anything"

    # The estimator applied each accepted registration before the next plan asked for a belief: the
    # plans (beliefs at plan time, candidates, chosen poses) and the true-frame curve are the same.
    assert [it.get("chosen_pose") for it in remote["iterations"]] == [
        it.get("chosen_pose") for it in local["iterations"]
    ]
    assert remote["completeness"] == local["completeness"]
    for r_it, l_it in zip(remote["iterations"], local["iterations"], strict=True):
        for key in ("belief_mean", "belief_cov", "expected_score", "chosen_index", "measurement"):
            assert r_it.get(key) == l_it.get(key), (l_it["iteration"], key)
    # Everything else recorded, apart from what only the fusing process knows and the simulator's
    # estimated-frame evaluation: with a remote planner the simulator does not get the fusion outcome
    # (it places the frame at the predicted map pose) and reads the estimator's belief before the
    # planner's pose has reached it.
    for run in (remote, local):
        for key in SIM_SIDE_RUN:
            run.pop(key)
        for it in run["iterations"]:
            for key in (*PLANNER_SIDE, *SIM_SIDE_ITERATION):
                it.pop(key, None)
    assert remote == local, first_difference(remote, local)

    probe = probe_factory([e_ep, p_ep])
    counters = probe.status("planner", "p0", timeout_s=5.0)["counters"]
    assert counters.get("pose.published") == len(accepted), json.dumps(counters)
    assert counters.get("pose.confirmed") == len(accepted), json.dumps(counters)
    assert "pose.unconfirmed" not in counters, json.dumps(counters)
