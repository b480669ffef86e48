"""The planner service's bounded inputs over real sessions (a real estimator node and a planner node in
threads of the test, Unix-socket loopback): an implausible K is refused and changes no map; plan
queries for unknown robots create no map and evict nothing; a flood of frames from one robot neither
starves another robot's plan nor grows what is held; a plan still sees every frame it announced; a
frame sent twice is fused once (the same seq of another robot is a new frame), while a restarted planner
fuses the frames a client sends it again."""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import zenoh

from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
from bridge.net.session import ZenohSettings, open_session
from bridge.nodes.planner import PlannerNode
from bridge.nodes.planner_state import PlannerNodeConfig
from bridge.wire import codecs
from mapping import DepthFrame
from mapping.camera import Camera
from mapping.geometry import planar_T
from planner import PlannerConfig, PlanRequest, Policy

pytestmark = pytest.mark.timeout(120)


def _frame(t_s: float, x: float, seq: int, cam: Camera | None = None, K: Any = None) -> DepthFrame:
    """A flat 0.6 m square 1.7 m in front of a camera looking along +y at (x, 0)."""
    cam = cam or Camera()
    depth = np.zeros((cam.height, cam.width), dtype=np.float32)
    half = int(0.3 / 1.7 * cam.fx)
    depth[int(cam.cy) - half : int(cam.cy) + half, int(cam.cx) - half : int(cam.cx) + half] = 1.7
    T = planar_T(x, -1.7, np.pi / 2) @ cam.T_base_cam
    return DepthFrame(t_s=t_s, depth_m=depth, K=cam.K if K is None else K, T_world_cam=T, seq=seq)


def _request(seed: int = 3) -> PlanRequest:
    return PlanRequest(t_s=2.0, dt_s=1.0, robot_pose=(1.0, -1.7, np.pi / 2), limits=(1.0, 1.6), rng_seed=seed)


def _until(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


class _Stack:
    def __init__(self, session: Any, node: PlannerNode, own: str, stop: threading.Event) -> None:
        self.session, self.node, self.keys, self.own = session, node, node.keys, own
        self.stop = stop  # set it to stop this planner node
        self._tracked: list[str] = []

    def track(self, robot_id: str) -> None:
        """Fixes of ``robot_id``'s target at t = 0, 1, 2 (a belief exists at every frame's time, 2.0)."""
        est = ZenohEstimatorPort(self.session, self.keys, robot_id, timeout_s=10.0)
        for k in range(3):
            est.update(float(k), np.array([0.5 * k, 0.0]))
        _until(lambda: self.node.counters["belief.received"] >= 3 * len(self._tracked) + 3, 10.0, "beliefs")
        self._tracked.append(robot_id)
        est.close()

    def robot(self, robot_id: str) -> dict[str, Any] | None:
        r = self.node.robots.get(robot_id)
        return None if r is None else {"fused": r.frames_fused, "handled": r.frames_handled}


@pytest.fixture
def stack_factory(endpoint: str, estimator: Any) -> Iterator[Callable[..., _Stack]]:
    stops: list[tuple[threading.Event, threading.Thread]] = []
    sessions: list[Any] = []

    def make(own: str | None = None, **node_kw: Any) -> _Stack:
        # Peers do not forward for each other: the test's session links to both nodes.
        own = own or endpoint.replace("zenoh.sock", f"planner{len(stops)}.sock")
        node = PlannerNode(
            ZenohSettings(listen=(own,), connect=(endpoint,)),
            planner_config=PlannerConfig(policy=Policy.TRACKING),
            node_config=PlannerNodeConfig(startup_wait_s=5.0, **node_kw),
        )
        stop = threading.Event()
        thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
        thread.start()
        stops.append((stop, thread))
        session = open_session(ZenohSettings(connect=(endpoint, own)))
        sessions.append(session)
        _until(lambda: node.estimator_alive and node.link.session is not None, 15.0, "the planner")
        return _Stack(session, node, own, stop)

    try:
        yield make
    finally:
        for session in sessions:
            session.close()
        for stop, thread in stops:
            stop.set()
            thread.join(10.0)
            assert not thread.is_alive()


def test_an_implausible_K_is_refused_and_changes_no_map(stack_factory: Callable[..., _Stack]) -> None:
    s = stack_factory()
    s.track("r1")
    pub = s.session.declare_publisher(s.keys.depth("r1"), congestion_control=zenoh.CongestionControl.BLOCK)
    time.sleep(0.3)  # matched
    bad = _frame(2.0, 1.0, 0, K=np.array([[1e-300, 0, 160.0], [0, 1e-300, 119.0], [0, 0, 1]]))
    outside = _frame(2.0, 1.0, 1, K=np.array([[277.19, 0, 900.0], [0, 277.19, 119.0], [0, 0, 1]]))
    for f in (bad, outside):
        pub.put(codecs.encode_depth(f))
    _until(
        lambda: s.node.counters["depth.rejected"] >= 2, 10.0, f"the rejections {s.node.counters.as_dict()}"
    )
    assert s.node.counters["depth.rejected.bad_value"] == 2 and s.node.counters["depth.received"] == 0
    pub.put(codecs.encode_depth(_frame(2.0, 1.0, 2)))  # a valid frame still goes through
    _until(lambda: s.node.counters["depth.fused"] == 1, 10.0, "the valid frame")
    assert s.robot("r1") == {"fused": 1, "handled": 3}


def test_plans_for_unknown_robots_create_no_map_and_evict_nothing(
    stack_factory: Callable[..., _Stack],
) -> None:
    s = stack_factory(max_robots=1)
    s.track("live")
    live = ZenohPlannerPort(s.session, s.keys, "live", timeout_s=20.0, retries=0)
    live.integrate(_frame(2.0, 1.0, 0))
    first = live.plan(_request())
    for k in range(4):
        s.track(f"stranger{k}")  # beliefs exist, so each plan is answered (on an empty map)
        port = ZenohPlannerPort(s.session, s.keys, f"stranger{k}", timeout_s=20.0, retries=0)
        assert not port.plan(_request()).degraded
        port.close()
    c = s.node.counters
    assert c["plan.unknown_robot"] == 4 and c["robots_created"] == 1 and c["robots_evicted"] == 0
    assert list(s.node.robots) == ["live"] and s.robot("live") == {"fused": 1, "handled": 1}
    again = live.plan(_request())  # the same map: the same answer
    assert again.best_index == first.best_index and again.best.base_pose == first.best.base_pose
    live.close()


def test_a_flood_from_one_robot_does_not_starve_another(stack_factory: Callable[..., _Stack]) -> None:
    s = stack_factory(max_pending_bytes=64 * 1024 * 1024)  # a backlog of 32 VGA frames
    s.track("flood")
    s.track("calm")
    vga = Camera(width=640, height=480, fx=554.38, fy=554.38, cx=320.0, cy=239.0)
    frame = _frame(2.0, 1.0, 0, cam=vga)
    block = zenoh.CongestionControl.BLOCK
    pub = s.session.declare_publisher(s.keys.depth("flood"), congestion_control=block)
    calm_pub = s.session.declare_publisher(s.keys.depth("calm"), congestion_control=block)
    time.sleep(0.3)
    # The loop is held at its next fusion while the flood arrives, so the backlog is there whatever the
    # machine's load (a loop faster than the sender would otherwise fuse the flood as it comes in).
    resume = threading.Event()
    fuse_one = s.node.frames.fuse_one

    def held_fuse_one(now: float, hold: bool = False) -> bool:
        resume.wait(60.0)
        return fuse_one(now, hold)

    s.node.frames.fuse_one = held_fuse_one  # type: ignore[method-assign]
    n_flood = 150
    for i in range(n_flood):  # ~1.2 MB each, far faster than they can be fused; each its own seq
        pub.put(codecs.encode_depth(dataclasses.replace(frame, seq=i)))
    _until(lambda: s.node.inbox.received("flood") == n_flood, 60.0, "the flood to arrive")
    fused_before = s.node.robots["flood"].frames_fused if "flood" in s.node.robots else 0
    backlog = s.node.inbox.waiting("flood")
    # the flood is queued up to the byte bound, the rest dropped stale: in arrival
    # order the calm robot would wait for all of it
    assert backlog >= 16 and s.node.counters["depth.dropped_stale"] >= n_flood - backlog - 1, backlog
    # The calm robot's frame and plan query straight on the wire (no client-side waiting to blur it).
    replies: queue.Queue[Any] = queue.Queue()
    calm_pub.put(codecs.encode_depth(_frame(2.0, 1.0, 0)))
    s.session.get(
        s.keys.plan("calm"),
        replies.put,
        payload=codecs.encode_plan_request(_request(), "calm"),
        attachment=b"frames=1",  # waits for its frame, behind at most a fusion per turn
        timeout=30.0,
    )
    resume.set()
    reply = replies.get(timeout=30.0)
    fused_at_answer = s.node.robots["flood"].frames_fused
    assert reply.ok is not None and not codecs.decode_plan_reply(reply.ok.payload.to_bytes()).degraded
    assert s.robot("calm") == {"fused": 1, "handled": 1}
    # Robots taken in turn: the calm robot's frame goes in after one flood frame at most and its plan
    # as soon as it is due (plans come before frames); in between the loop keeps fusing flood frames
    # while the plan's two belief/at answers travel, one per pass. Far fewer than the backlog.
    assert fused_at_answer - fused_before <= backlog // 2, (backlog, fused_before, fused_at_answer)
    c = s.node.counters
    _until(lambda: c["depth.dropped_stale"] + c["depth.fused"] == n_flood + 1, 60.0, "the flood handled")
    assert c["depth.dropped_stale"] > 0 and s.robot("flood")["handled"] == n_flood  # type: ignore[index]
    assert s.node.inbox.nbytes == 0


def test_a_plan_keeps_the_frames_it_announced_through_a_burst(stack_factory: Callable[..., _Stack]) -> None:
    s = stack_factory(max_pending_frames=4, plan_frames_wait_s=20.0)
    s.track("burst")
    pub = s.session.declare_publisher(s.keys.depth("burst"), congestion_control=zenoh.CongestionControl.BLOCK)
    time.sleep(0.3)
    replies: queue.Queue[Any] = queue.Queue()
    # The plan announces 4 frames before they arrive; then 4 + 20 frames come in one burst.
    s.session.get(
        s.keys.plan("burst"),
        replies.put,
        payload=codecs.encode_plan_request(_request(), "burst"),
        attachment=b"frames=4",
        timeout=60.0,
    )
    _until(lambda: len(s.node.plans.pending) == 1, 10.0, "the plan to wait")
    for i in range(24):
        pub.put(codecs.encode_depth(_frame(2.0, 1.0 + 0.01 * i, i)))
    reply = replies.get(timeout=60.0)
    fused_at_reply = s.robot("burst")["fused"]  # type: ignore[index]
    assert reply.ok is not None and not codecs.decode_plan_reply(reply.ok.payload.to_bytes()).degraded
    c = s.node.counters
    # Over the bound, later frames were dropped, never the 4 announced ones, and all 4 were fused first.
    assert c["depth.dropped_stale"] >= 1 and c["depth.dropped_announced"] == 0
    assert fused_at_reply >= 4 and c["plan.frames_missing"] == 0


def test_a_frame_sent_twice_is_fused_once(stack_factory: Callable[..., _Stack]) -> None:
    s = stack_factory()
    s.track("r1")
    s.track("r2")
    block = zenoh.CongestionControl.BLOCK
    pubs = {r: s.session.declare_publisher(s.keys.depth(r), congestion_control=block) for r in ("r1", "r2")}
    time.sleep(0.3)  # matched
    c = s.node.counters
    payload = codecs.encode_depth(_frame(2.0, 1.0, 0))
    pubs["r1"].put(payload)
    _until(lambda: c["depth.fused"] == 1, 10.0, "the first frame")
    odds = s.node.robots["r1"].session.voxel_map.log_odds.copy()
    assert np.count_nonzero(odds) > 0  # the frame changed the map: a second fusion would change it again
    pubs["r1"].put(payload)
    _until(lambda: c["depth.rejected.duplicate"] == 1, 10.0, f"the duplicate {c.as_dict()}")
    assert s.robot("r1") == {"fused": 1, "handled": 2} and c["depth.received"] == 1
    assert np.array_equal(s.node.robots["r1"].session.voxel_map.log_odds, odds)
    pubs["r2"].put(payload)  # the same seq from another robot: that robot's first frame
    _until(lambda: s.robot("r2") == {"fused": 1, "handled": 1}, 10.0, "the other robot's frame")
    # r1 restarted: seq 0 again, on a frame taken after everything accepted from it, is a new frame.
    pubs["r1"].put(codecs.encode_depth(_frame(2.5, 1.2, 0)))
    _until(lambda: s.robot("r1") == {"fused": 2, "handled": 3}, 15.0, f"the renumbered frame {c.as_dict()}")
    assert c["depth.seq_restarted"] == 1 and c["depth.rejected.duplicate"] == 1
    assert not np.array_equal(s.node.robots["r1"].session.voxel_map.log_odds, odds)


def test_a_restarted_planner_fuses_the_frames_sent_again(stack_factory: Callable[..., _Stack]) -> None:
    first = stack_factory()
    first.track("r")
    port = ZenohPlannerPort(first.session, first.keys, "r", timeout_s=20.0, retries=2)
    frames = [_frame(2.0, 1.0, 0), _frame(2.0, 1.1, 1)]
    for f in frames:
        port.integrate(f)
    assert not port.plan(_request()).degraded
    assert first.robot("r") == {"fused": 2, "handled": 2}
    # The same frames from another client of the same robot id (e.g. a resend to a planner that never
    # went away): every one a duplicate, the map untouched.
    odds = first.node.robots["r"].session.voxel_map.log_odds.copy()
    again = ZenohPlannerPort(first.session, first.keys, "r", timeout_s=20.0, retries=0)
    for f in frames:
        again.integrate(f)
    again.close()
    c = first.node.counters
    _until(lambda: c["depth.rejected.duplicate"] == 2, 10.0, f"the duplicates {c.as_dict()}")
    assert first.robot("r") == {"fused": 2, "handled": 4}
    assert np.array_equal(first.node.robots["r"].session.voxel_map.log_odds, odds)
    # A planner restarted at the same endpoint knows no frame: the port sends both again, both fused.
    first.stop.set()
    _until(lambda: first.node.link.session is None, 10.0, "the first planner to stop")
    second = stack_factory(own=first.own)
    assert not port.plan(_request()).degraded
    assert second.robot("r") == {"fused": 2, "handled": 2}
    assert second.node.counters["depth.rejected"] == 0
    port.close()
