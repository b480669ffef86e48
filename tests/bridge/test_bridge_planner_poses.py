"""The planner service's registration output: each accepted registration goes out on the target's
``pose`` key (JSON, per-robot seq, source = the planner's id), and the next belief/at of that target
waits for the belief naming that pose, boundedly. Real zenoh sessions on loopback."""

from __future__ import annotations

import queue
import time
from typing import Any, Literal

import numpy as np
import pytest

from bridge.net.session import ZenohSettings, open_session
from bridge.nodes.planner import PlannerNode
from bridge.wire.pose import decode_pose
from mapping.registration import RegistrationConfig

pytestmark = pytest.mark.bridge


def _node(endpoint: str, mode: Literal["off", "on"] = "on") -> PlannerNode:
    return PlannerNode(
        ZenohSettings(connect=(endpoint,)), node_id="p7", registration=RegistrationConfig(mode=mode)
    )


def test_registration_mode_reaches_every_robot_map(endpoint: str) -> None:
    assert _node(endpoint, "on").frames.planning_session().tracker is not None
    assert _node(endpoint, "off").frames.planning_session().tracker is None
    assert PlannerNode(ZenohSettings(connect=(endpoint,))).frames.planning_session().tracker is None


def test_accepted_registration_is_published_and_awaited(endpoint: str) -> None:
    got: queue.Queue[Any] = queue.Queue()
    with open_session(ZenohSettings(listen=(endpoint,))) as listener:
        sub = listener.declare_subscriber(ZenohSettings().keys.pose("t3"), got.put)
        node = _node(endpoint)
        with open_session(node.settings) as session:
            node.link.session = session
            robot = node.frames.new_robot("r1")
            time.sleep(0.3)  # the subscriber is matched
            cov = np.diag([1e-4, 2e-4, 3e-3])
            cov[0, 1] = cov[1, 0] = 1e-5
            for k in range(2):
                node.poses.publish_pose("t3", robot, 1.0 + k, (np.array([0.1 * k, -0.2, 0.3]), cov))
            samples = [got.get(timeout=5.0) for _ in range(2)]
            msgs = [decode_pose(s.payload.to_bytes(), str(s.encoding)) for s in samples]
            assert [m.seq for m in msgs] == [0, 1] and {m.source for m in msgs} == {"p7"}
            assert msgs[1].t == 2.0 and msgs[1].pose().tolist() == [0.1, -0.2, 0.3]
            assert np.array_equal(msgs[0].cov_matrix(), cov)
            assert node.counters["pose.published"] == 2

            now = time.monotonic()
            assert node.poses.pending("t3", now) and not node.poses.pending("other", now)
            node.poses.confirmed("t3", ("pose", 1.0, 0))  # an earlier pose: still waiting for seq 1
            node.poses.confirmed("t3", ("position", 2.0, 1))
            assert node.poses.pending("t3", now)
            node.poses.confirmed("t3", ("pose", 2.0, 1))
            assert not node.poses.pending("t3", now) and node.counters["pose.confirmed"] == 1

            # A pose the estimator never confirms (refused, or lost) holds the target for a bounded time.
            node.poses.pose_wait_s = 0.05
            node.poses.publish_pose("t3", robot, 3.0, (np.zeros(3), cov))
            assert node.poses.pending("t3", time.monotonic())
            assert not node.poses.pending("t3", time.monotonic() + 0.1)
            assert node.counters["pose.unconfirmed"] == 1 and robot.pose_seq == 3
        sub.undeclare()
