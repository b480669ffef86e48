"""Depth registration through Zenoh: estimator, planner and simulator as real processes on loopback,
``[registration] mode = "on"``. The planner service registers each frame to its map, publishes each
accepted registration on ``target/{id}/pose`` and asks for its next belief only once the estimator has
applied it, so the estimator sees the in-process sequence of measurements; each frame's fusion outcome
comes back to the simulator once final, so the whole episode record equals the in-process one."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from system_stack import REGISTRATION_CONFIG, first_difference, in_process_run, network_log, read_run

pytestmark = [pytest.mark.system, pytest.mark.timeout(180)]

SEED = 0  # six of its seven frames register (the first has no surface to register to)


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
    frames = sum("fused_map_pose" in it for it in local["iterations"])
    assert frames == len(local["iterations"]), "every iteration's frame has its fusion outcome recorded"

    # Every field the simulator records, per iteration and per run, to the bit: the plans, the beliefs,
    # the fusion outcome each frame's integrate returned (fused, fused_map_pose, the registration record
    # but its wall-clock time_ms, which strip_timing removes with the other timings), and the
    # estimated- and aligned-frame evaluation that places each frame at the pose the planner fused it.
    assert remote == local, first_difference(remote, local)

    probe = probe_factory([e_ep, p_ep])
    counters = probe.status("planner", "p0", timeout_s=5.0)["counters"]
    assert counters.get("pose.published") == len(accepted), json.dumps(counters)
    assert counters.get("pose.confirmed") == len(accepted), json.dumps(counters)
    assert counters.get("fusion.published") == frames, json.dumps(counters)
    assert "pose.unconfirmed" not in counters, json.dumps(counters)
