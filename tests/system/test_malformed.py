"""Malformed payloads on every input key of the real planner process (depth, belief, plan), then valid
traffic: the planner counts every rejection by reason, never crashes, answers every bad plan query
with an error reply, and afterwards still plans exactly what an in-process planner plans."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import zenoh
from system_payloads import bad_belief_payloads, bad_depth_payloads, bad_plan_payloads, synthetic_frame

from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
from bridge.errors import PlanRemoteError
from bridge.wire import codecs
from sim.ports import DepthFrame, PlanRequest

pytestmark = [pytest.mark.system, pytest.mark.timeout(150)]

N_PER_KEY = 1000


def test_planner_survives_malformed_input_and_still_plans_correctly(services, probe_factory) -> None:
    est = services.start_service("estimator", "estimator", "--node-id", "e0")
    e_ep = est.endpoints[0]
    plan = services.start_service("planner", "planner", "--connect", e_ep, "--node-id", "p0")
    p_ep = plan.endpoints[0]
    probe = probe_factory([e_ep, p_ep])
    assert probe.wait_alive("estimator"), est.log_text(2000)
    assert probe.wait_alive("planner"), plan.log_text(2000)
    session, keys = probe.session, probe.keys
    rng = np.random.default_rng(7)

    # Depth and belief: published samples (fire and forget); the status counters show what arrived.
    # BLOCK: a flood from one publisher must reach the planner whole (the default drops on a full queue).
    block = zenoh.CongestionControl.BLOCK
    depth_pub = session.declare_publisher(keys.depth("fuzz"), congestion_control=block)
    belief_pub = session.declare_publisher(keys.belief("fuzz"), congestion_control=block)
    for _ in range(50):  # publishers match the planner's wildcard subscribers before the flood
        if depth_pub.matching_status.matching and belief_pub.matching_status.matching:
            break
        time.sleep(0.05)
    bad_depth = bad_depth_payloads(rng, N_PER_KEY)
    bad_belief = bad_belief_payloads(rng, N_PER_KEY)
    for raw in bad_depth:
        depth_pub.put(raw)
    for raw in bad_belief:
        belief_pub.put(raw)

    # Plan queries: each malformed request must get an error reply (not a timeout, not a crash).
    error_replies = 0
    for payload, attachment in bad_plan_payloads(rng, N_PER_KEY):
        for reply in session.get(keys.plan("fuzz"), payload=payload, attachment=attachment, timeout=5.0):
            assert reply.ok is None
            with pytest.raises(PlanRemoteError):
                codecs.decode_plan_reply(reply.err.payload.to_bytes())
            error_replies += 1
    assert error_replies == N_PER_KEY

    status = probe.status(
        "planner",
        "p0",
        timeout_s=10.0,
        until=lambda s: (
            # A flood from one robot beyond its bounded queue loses its oldest frames before decoding.
            s["counters"].get("depth.rejected", 0) + s["counters"].get("depth.dropped_stale", 0) >= N_PER_KEY
            and s["counters"].get("belief.rejected", 0) >= N_PER_KEY
        ),
    )
    c = status["counters"]
    assert (
        c["depth.rejected"] + c.get("depth.dropped_stale", 0) == N_PER_KEY and c.get("depth.received", 0) == 0
    )
    assert c["depth.rejected"] >= 32  # at least the queue's worth was decoded and refused
    assert c["belief.rejected"] == N_PER_KEY and c.get("belief.received", 0) == 0
    assert c["plan.rejected"] == N_PER_KEY and c["plan.queries"] == N_PER_KEY
    assert c.get("plan.answered", 0) == 0 and not any(k.endswith("internal_error") for k in c)
    reasons = {k.split(".", 2)[2] for k in c if ".rejected." in k}
    assert {"bad_type", "bad_shape", "not_json", "bad_value"} <= reasons, reasons
    assert plan.running() and est.running()

    # Valid traffic afterwards: the same plan as the in-process planner, bit for bit.
    est_port = ZenohEstimatorPort(session, keys, "good", timeout_s=5.0)
    plan_port = ZenohPlannerPort(session, keys, "good", timeout_s=30.0, retries=0)
    from sim.local import local_ports
    from sim.settings import SystemConfig

    cfg = SystemConfig()
    local_est, local_plan = local_ports(cfg.estimator, cfg.map, cfg.planner)
    local_est.start_episode("good")
    local_plan.start_episode("good")
    for k in range(3):
        xy = np.array([0.5 * k, 0.02 * k])
        remote = est_port.update(float(k), xy)
        local = local_est.update(float(k), xy)
        assert np.array_equal(remote.mean, local.mean) and np.array_equal(remote.cov, local.cov)
    frame: DepthFrame = synthetic_frame(t_s=2.0, object_xy=(1.0, 0.04))
    plan_port.integrate(frame)
    local_plan.integrate(frame)
    request = PlanRequest(
        t_s=2.0, dt_s=1.0, robot_pose=(1.0, -1.7, np.pi / 2), limits=(1.0, np.pi / 2), rng_seed=11
    )
    got = plan_port.plan(request)
    want = local_plan.plan(request)
    assert not got.degraded
    assert got.best.base_pose == want.best.base_pose and got.best_index == want.best_index
    got_scores = np.array([c.score for c in got.candidates])
    assert np.isfinite(got_scores).any()  # something was scored, so the comparison means something
    assert np.array_equal(got_scores, [c.score for c in want.candidates], equal_nan=True)
    assert got.expected_score == want.expected_score
    after = probe.status("planner", "p0", until=lambda s: s["counters"].get("plan.answered", 0) >= 1)
    assert (
        after["counters"]["depth.fused"] == 1 and after["counters"]["depth.rejected"] == c["depth.rejected"]
    )
    est_port.close()
    plan_port.close()
    json.dumps(after)  # the status is plain JSON
    assert plan.stop() == 0 and est.stop() == 0  # SIGTERM: both services shut down cleanly
