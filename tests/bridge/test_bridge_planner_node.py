"""The planner service's loop never waits on a ``belief/at`` query: an estimator that holds the
planner's queries unanswered does not stop other inputs, and the plan is answered degraded at the
query timeout. Real sessions on loopback; the planner node runs in a thread of the test."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from bridge.net.session import ZenohSettings, open_session
from bridge.nodes.planner import PlannerNode
from bridge.nodes.planner_state import PlannerNodeConfig
from bridge.wire import codecs
from estimator.belief import Belief
from planner import PlannerConfig, PlanRequest, Policy

QUERY_TIMEOUT_S = 2.0


def _belief(t_s: float) -> Belief:
    return Belief(t=t_s, mean=np.array([0.5 * t_s, 0.0, 0.5, 0.0]), cov=np.eye(4) * 0.01, q_c=0.01)


def _publish_belief(pub: Any, target_id: str, t_s: float, seq: int) -> None:
    b = _belief(t_s)
    msg = codecs.BeliefMsg(
        current=b, predicted=b.predict(t_s + 1.0), seq=seq, backend="test", target_id=target_id
    )
    pub.put(codecs.encode_belief(msg), encoding="application/json")


class _SilentEstimator:
    """Declares an estimator's liveliness token and ``belief/at`` queryable, and holds every query
    without answering it until ``release()`` (as a busy or half-dead estimator would). It publishes its
    status like the real one, so the planner counts it alive (a token alone does not)."""

    def __init__(self, session: Any, keys: Any) -> None:
        self.held: queue.Queue[Any] = queue.Queue()
        self.token = session.liveliness().declare_token(keys.alive("estimator", "slow"))
        self.queryable = session.declare_queryable(keys.belief_at("*"), self.held.put)
        self._status = session.declare_publisher(keys.status("estimator", "slow"))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._publish_status, daemon=True)
        self._thread.start()

    def _publish_status(self) -> None:
        while not self._stop.wait(0.2):
            self._status.put(b'{"node": "estimator", "node_id": "slow", "counters": {}}')

    def release(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self._status.undeclare()
        while True:
            try:
                q = self.held.get_nowait()
            except queue.Empty:
                break
            with q:
                pass  # finished without a reply
        self.queryable.undeclare()
        self.token.undeclare()


@pytest.fixture
def setup(endpoint: str) -> Iterator[tuple[Any, PlannerNode, _SilentEstimator]]:
    with open_session(ZenohSettings(listen=(endpoint,))) as session:
        keys = ZenohSettings().keys
        silent = _SilentEstimator(session, keys)
        node = PlannerNode(
            ZenohSettings(connect=(endpoint,)),
            planner_config=PlannerConfig(policy=Policy.TRACKING),
            node_config=PlannerNodeConfig(belief_query_timeout_s=QUERY_TIMEOUT_S, startup_wait_s=5.0),
        )
        stop = threading.Event()
        thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
        thread.start()
        try:
            deadline = time.monotonic() + 10.0
            while not node.estimator_alive and time.monotonic() < deadline:
                time.sleep(0.02)
            assert node.estimator_alive, "the planner never saw the estimator's token"
            yield session, node, silent
        finally:
            silent.release()
            stop.set()
            thread.join(10.0)
            assert not thread.is_alive()


def test_a_held_belief_query_does_not_block_other_inputs(setup: tuple[Any, PlannerNode, Any]) -> None:
    session, node, silent = setup
    keys = node.keys
    pub = session.declare_publisher(keys.belief("r1"))
    time.sleep(0.3)  # the planner's belief subscriber is matched
    _publish_belief(pub, "r1", 1.0, seq=1)
    deadline = time.monotonic() + 5.0
    while node.counters["belief.received"] < 1 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert node.counters["belief.received"] == 1

    replies: queue.Queue[Any] = queue.Queue()
    req = PlanRequest(t_s=1.0, dt_s=1.0, robot_pose=(0.5, -1.7, np.pi / 2), limits=(1.0, 1.6), rng_seed=3)
    t_sent = time.monotonic()
    session.get(keys.plan("r1"), replies.put, payload=codecs.encode_plan_request(req, "r1"), timeout=10.0)

    silent.held.put(silent.held.get(timeout=5.0))  # the planner asked the estimator (held) ...
    _publish_belief(pub, "r1", 2.0, seq=2)  # ... and, while that query is held, more input arrives
    deadline = time.monotonic() + QUERY_TIMEOUT_S + 5.0
    while node.counters["belief.received"] < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    # A loop blocked on the query would answer the plan (at the timeout) before it read the belief.
    assert node.counters["belief.received"] == 2 and replies.empty(), "the loop waited on the query"

    reply = replies.get(timeout=QUERY_TIMEOUT_S + 5.0)
    waited = time.monotonic() - t_sent
    assert reply.ok is not None, reply.err and reply.err.payload.to_bytes()
    result = codecs.decode_plan_reply(reply.ok.payload.to_bytes())
    assert result.degraded and result.degraded_reason == "belief query failed (estimator error: Timeout)"
    assert waited >= QUERY_TIMEOUT_S * 0.9  # answered at the query timeout, not before
    assert node.counters["belief.queries_failed"] >= 1 and node.counters["plan.degraded"] == 1
