"""What the plan client trusts (reach limits, the bound planner's zid) and the planner's view of the
estimator (a token plus recent traffic). Plain functions, then real sessions on a private endpoint."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from bridge.clients import PlanTimeoutError, ZenohPlannerPort
from bridge.clients.plan_checks import out_of_reach
from bridge.net.session import ZenohSettings, open_session
from bridge.nodes.estimator_watch import EstimatorWatch
from bridge.wire.plans import encode_plan_reply
from planner import Candidate, PlanRequest, PlanResult

REQUEST = PlanRequest(t_s=0.0, dt_s=1.0, robot_pose=(0.0, -1.7, np.pi / 2), limits=(1.0, 1.6), rng_seed=3)


def _result(pose: tuple[float, float, float], degraded: bool = False) -> PlanResult:
    c = Candidate(base_pose=pose, T_world_cam=np.eye(4), feasible=True, score=1.0)
    return PlanResult(
        best=c,
        best_index=0,
        expected_score=1.0,
        candidates=(c,),
        timing_ms={"total": 1.0},
        degraded=degraded,
        degraded_reason="estimator lost" if degraded else "",
        policy="tracking",
        n_samples=1,
    )


@pytest.mark.parametrize(
    ("pose", "needle"),
    [
        ((99.0, -99.0, 3.0), "m away"),
        ((0.0, -0.65, np.pi / 2), "m away"),  # 1.05 m: just beyond v_max * dt
        ((0.0, -1.7, np.pi / 2 + 1.7), "turn"),  # 1.7 rad > omega_max * dt
        ((float("nan"), 0.0, 0.0), "not finite"),
    ],
)
def test_out_of_reach_names_the_broken_limit(pose: tuple[float, float, float], needle: str) -> None:
    why = out_of_reach(_result(pose), REQUEST)
    assert why is not None and needle in why
    assert (
        out_of_reach(_result(pose, degraded=True), REQUEST) is None
    )  # a flagged fallback is the planner's call


@pytest.mark.parametrize(
    "pose", [(0.0, -1.7, np.pi / 2), (0.0, -0.7, np.pi / 2), (0.6, -1.2, np.pi / 2 - 1.6)]
)
def test_within_reach_passes(pose: tuple[float, float, float]) -> None:
    assert out_of_reach(_result(pose), REQUEST) is None


def test_a_no_reach_fallback_is_within_the_limits_even_unflagged() -> None:
    from estimator.belief import Belief
    from planner import Planner, VoxelSets

    g = np.mgrid[-0.4:0.4:0.05, -0.4:0.4:0.05, 0.05:0.8:0.05].reshape(3, -1).T
    shell = g[np.abs(np.linalg.norm(g - [0.0, 0.0, 0.4], axis=1) - 0.35) < 0.03]
    sets = VoxelSets(shell[shell[:, 0] > 0], shell[shell[:, 0] <= 0], 0.05)
    belief = Belief(0.0, np.array([0.0, 0.0, 0.5, 0.0]), np.diag([0.01, 0.01, 0.004, 0.004]), q_c=0.01)
    request = replace(REQUEST, robot_pose=(5.0, 3.0, -2.0), limits=(0.5, 0.4))
    for policy in ("mc", "tracking"):
        plan = Planner().plan_sets(
            sets, belief, belief.predict(1.0), request.robot_pose, request.limits, 1.0, policy=policy
        )
        assert plan.degraded and "toward the object" in plan.degraded_reason
        assert out_of_reach(replace(plan, degraded=False), request) is None


def test_estimator_watch_needs_a_token_and_recent_traffic() -> None:
    w = EstimatorWatch(silence_s=3.0)
    assert w.update(0.0) is None and not w.alive
    w.token("mua/v1/alive/estimator/e0", present=True)
    assert w.update(0.1) is None and not w.alive  # a token alone
    assert "nothing else from it yet" in w.why_not(0.1)
    w.evidence(0.2)
    assert w.update(0.2) == "up" and w.alive
    assert w.update(3.1) is None and w.alive
    assert w.update(3.3) == "lost" and "nothing from it for 3.1 s" in w.why_not(3.3)
    w.evidence(4.0)
    assert w.update(4.0) == "up"
    w.token("mua/v1/alive/estimator/e0", present=False)
    assert w.update(4.1) == "lost" and w.why_not(4.1) == "no liveliness token"


class _FakePlanner:
    """A peer that publishes a planner status (its own zid) and answers plans with ``reply``."""

    def __init__(self, session: Any, keys: Any, reply: bytes) -> None:
        zid = str(session.zid())
        self._stop = threading.Event()
        self.asked = 0
        pub = session.declare_publisher(keys.status("planner", "fake"))
        token = session.liveliness().declare_token(keys.alive("planner", "fake"))

        def answer(query: Any) -> None:
            self.asked += 1
            query.reply(query.key_expr, reply)

        qbl = session.declare_queryable(keys.plan("*"), answer)

        def loop() -> None:
            while not self._stop.wait(0.1):
                pub.put(json.dumps({"node": "planner", "node_id": "fake", "zid": zid}).encode())
            qbl.undeclare()
            token.undeclare()
            pub.undeclare()

        self._thread = threading.Thread(target=loop, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


def test_a_bound_planner_reply_out_of_reach_is_refused_counted_and_retried(endpoint: str) -> None:
    keys = ZenohSettings().keys
    with (
        open_session(ZenohSettings(listen=(endpoint,))) as a,
        open_session(ZenohSettings(connect=(endpoint,))) as b,
    ):
        fake = _FakePlanner(a, keys, encode_plan_reply(_result((99.0, -99.0, 3.0))))
        port = ZenohPlannerPort(b, keys, "r0", timeout_s=2.0, retries=2, retry_backoff_s=0.05)
        try:
            with pytest.raises(PlanTimeoutError) as err:
                port.plan(REQUEST)
        finally:
            port.close()
            fake.close()
    assert port.refused == {"foreign": 0, "out_of_reach": 3}
    assert fake.asked == 3 and port.binding.node_id == "fake"
    assert "reply refused" in str(err.value) and "m away" in str(err.value)


def test_the_port_follows_its_planner_to_a_new_session(endpoint: str) -> None:
    keys = ZenohSettings().keys
    good = encode_plan_reply(_result((0.0, -1.2, np.pi / 2)))
    with open_session(ZenohSettings(listen=(endpoint,))) as robot:
        port = ZenohPlannerPort(robot, keys, "r0", timeout_s=3.0, retries=0, planner_node_id="fake")
        try:
            with open_session(ZenohSettings(connect=(endpoint,))) as a:
                first = _FakePlanner(a, keys, good)
                assert port.plan(REQUEST).best.base_pose[1] == pytest.approx(-1.2)
                assert port.binding.zid == str(a.zid())
                first.close()
            # The same planner id, restarted: another session; the port re-binds from its status.
            with open_session(ZenohSettings(connect=(endpoint,))) as c:
                second = _FakePlanner(c, keys, good)
                deadline = time.monotonic() + 5.0
                while port.binding.zid != str(c.zid()) and time.monotonic() < deadline:
                    time.sleep(0.05)
                assert port.binding.zid == str(c.zid())
                assert port.plan(replace(REQUEST, iteration=1)).best.base_pose[1] == pytest.approx(-1.2)
                second.close()
        finally:
            port.close()
    assert port.refused == {"foreign": 0, "out_of_reach": 0}
