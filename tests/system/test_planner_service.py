"""The planner service's frame handling with real estimator and planner processes: a frame whose
belief does not exist yet waits for it (and is fused in the object frame at its own time once the
measurement arrives); a frame the estimator has moved past is fused with the last earlier belief
predicted to its time, or dropped when there is none; each case counted."""

from __future__ import annotations

import time

import numpy as np
import pytest
from system_payloads import synthetic_frame

from bridge.clients import PlanTimeoutError, ZenohEstimatorPort, ZenohPlannerPort
from bridge.errors import PlanRemoteError
from bridge.net.session import ZenohSettings, open_session
from sim.ports import PlanRequest

pytestmark = [pytest.mark.system, pytest.mark.timeout(90)]


def test_frame_waits_for_its_belief_then_is_fused(services, probe_factory) -> None:
    e_ep = services.start_service("estimator", "estimator", "--node-id", "e0").endpoints[0]
    p_ep = services.start_service("planner", "planner", "--connect", e_ep, "--node-id", "p0").endpoints[0]
    probe = probe_factory([e_ep, p_ep])
    assert probe.wait_alive("estimator") and probe.wait_alive("planner")
    est = ZenohEstimatorPort(probe.session, probe.keys, "late", timeout_s=5.0)
    # The frames go out ahead of their beliefs on purpose: integrate must not wait for their outcomes.
    plan = ZenohPlannerPort(probe.session, probe.keys, "late", 20.0, 0, outcome_timeout_s=0.0)

    plan.integrate(synthetic_frame(t_s=0.0, object_xy=(0.0, 0.0)))  # no measurement of "late" yet
    time.sleep(1.2)  # the planner asks the estimator (unknown target) and keeps the frame
    waiting = probe.status("planner", "p0", until=lambda s: "late" in s["robots"])
    assert waiting["robots"]["late"] == {"frames_fused": 0, "frames_handled": 0, "pending": 1}

    est.update(0.0, np.array([0.0, 0.0]))  # the belief at the frame's time now exists
    fused = probe.status("planner", "p0", until=lambda s: s["robots"]["late"]["frames_fused"] == 1)
    assert fused["counters"]["depth.fused"] == 1 and "depth.fused_predicted" not in fused["counters"]

    # A later frame and a plan: answered normally, with both frames fused.
    est.update(1.0, np.array([0.5, 0.0]))
    plan.integrate(synthetic_frame(t_s=1.0, object_xy=(0.5, 0.0), seq=1))
    result = plan.plan(
        PlanRequest(t_s=1.0, dt_s=1.0, robot_pose=(0.5, -1.7, np.pi / 2), limits=(1.0, 1.6), rng_seed=3)
    )
    assert not result.degraded and np.isfinite(result.expected_score)

    # Between two measurements the estimator has moved past: fused with the earlier belief predicted
    # to the frame's time (counted apart). Before every known belief: nothing can place it, dropped at once.
    plan.integrate(synthetic_frame(t_s=0.5, object_xy=(0.25, 0.0), seq=2))
    plan.integrate(synthetic_frame(t_s=-1.0, object_xy=(-0.5, 0.0), seq=3))
    done = probe.status("planner", "p0", until=lambda s: s["robots"]["late"]["frames_handled"] == 4)
    assert done["counters"]["depth.fused_predicted"] == 1
    assert done["counters"]["depth.dropped_no_belief"] == 1
    assert done["robots"]["late"] == {"frames_fused": 3, "frames_handled": 4, "pending": 0}

    # A request the planner refuses is an error at once, not retried (a timeout would be).
    bogus = PlanRequest(
        t_s=1.0, dt_s=1.0, robot_pose=(0.5, -1.7, 0.0), limits=(1.0, 1.6), rng_seed=1, policy="telepathy"
    )
    n_before = len(plan.log)
    with pytest.raises(PlanRemoteError, match="telepathy"):
        plan.plan(bogus)
    assert len(plan.log) == n_before
    est.close()
    plan.close()


def test_plan_query_with_no_planner_raises_after_the_last_retry(prefix: str, caplog) -> None:  # type: ignore[no-untyped-def]
    settings = ZenohSettings(listen=("tcp/127.0.0.1:0",), prefix=prefix)
    with open_session(settings) as session:
        port = ZenohPlannerPort(
            session, settings.keys, "alone", timeout_s=0.2, retries=2, retry_backoff_s=0.05
        )
        request = PlanRequest(t_s=0.0, dt_s=1.0, robot_pose=(0.0, 0.0, 0.0), limits=(1.0, 1.0), rng_seed=0)
        with (
            caplog.at_level("WARNING", logger="bridge.clients"),
            pytest.raises(PlanTimeoutError, match="3 attempts"),
        ):
            port.plan(request)
        port.close()
    attempts = [r.getMessage() for r in caplog.records if "plan query" in r.getMessage()]
    assert len(attempts) == 3 and "(attempt 3 of 3)" in attempts[-1] and "no planner answered" in attempts[0]
