"""Fusion outcomes through Zenoh (real sessions on Unix-socket loopback): the planner service publishes
each frame's outcome once final (a pose: after its belief or the pose wait), and
``ZenohPlannerPort.integrate`` returns the outcome of the frame it sent, equal to the in-process one; a
timeout, a dropped frame, a stale or malformed outcome are counted and never mistaken for the answer."""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from test_bridge_fusion_codec import assert_outcomes_identical

from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
from bridge.net.session import ZenohSettings, open_session
from bridge.nodes.planner import PlannerNode
from bridge.nodes.planner_state import PlannerNodeConfig
from bridge.wire import codecs
from bridge.wire.fusion import FUSION_ENCODING, decode_fusion, dropped_msg, encode_fusion, fusion_msg
from estimator import SmootherConfig
from mapping import DepthFrame, MapConfig
from mapping.camera import Camera
from mapping.geometry import planar_T
from mapping.registration import RegistrationConfig, RegistrationResult
from mapping.voxel_map import IntegrateStats
from planner import PlannerConfig, Policy
from planner.map_frame import FusionOutcome

pytestmark = [pytest.mark.bridge, pytest.mark.timeout(180)]
KEYS = ZenohSettings().keys
PLANNER = PlannerConfig(policy=Policy.TRACKING)
REG_ON = RegistrationConfig(mode="on")


def _until(cond: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


@pytest.fixture
def planner_node(endpoint: str, estimator: Any) -> Iterator[tuple[PlannerNode, str]]:
    """A registration-on planner node in a thread, linked to the estimator; yields it and its endpoint."""
    own = endpoint.replace("zenoh.sock", "planner.sock")
    node = PlannerNode(
        ZenohSettings(listen=(own,), connect=(endpoint,)),
        planner_config=PLANNER,
        node_config=PlannerNodeConfig(startup_wait_s=5.0),
        registration=REG_ON,
    )
    stop = threading.Event()
    thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
    thread.start()
    try:
        _until(lambda: node.estimator_alive and node.link.session is not None, 15.0, "the planner")
        yield node, own
    finally:
        stop.set()
        thread.join(10.0)
        assert not thread.is_alive()


def _episode() -> list[tuple[float, np.ndarray, DepthFrame]]:
    """Six steps of a bunny moving along +x: a fix (seeded noise) and a depth frame of it at each."""
    from mua_bench.scenes import bunny_scene, render_depth

    scene, cam, rng = bunny_scene(), Camera(), np.random.default_rng(5)
    steps = []
    for k in range(6):
        t = float(k)
        T_world_obj = planar_T(0.4 * t, -0.2, 0.0)
        az = -0.35 * k
        T_obj_cam = planar_T(1.7 * np.cos(az), 1.7 * np.sin(az), az + np.pi) @ cam.T_base_cam
        depth = render_depth(scene, cam, T_obj_cam)
        fix = T_world_obj[:2, 3] + rng.normal(0.0, 0.02, 2)
        steps.append(
            (t, fix, DepthFrame(t_s=t, depth_m=depth, K=cam.K, T_world_cam=T_world_obj @ T_obj_cam, seq=k))
        )
    return steps


def _without_time(out: FusionOutcome | None) -> FusionOutcome | None:
    """The outcome with the registration's wall-clock time zeroed (the one field two runs never share)."""
    if out is None or out.registration is None:
        return out
    return dataclasses.replace(out, registration=dataclasses.replace(out.registration, time_ms=0.0))


def test_integrate_returns_the_in_process_outcome(
    endpoint: str, planner_node: tuple[PlannerNode, str]
) -> None:
    from sim.local import local_ports

    node, own = planner_node
    local_est, local_plan = local_ports(SmootherConfig(), MapConfig(), PLANNER, REG_ON)
    local_est.start_episode("fx")
    local_plan.start_episode("fx")
    with open_session(ZenohSettings(connect=(endpoint, own))) as session:
        est = ZenohEstimatorPort(session, KEYS, "fx", timeout_s=10.0)
        port = ZenohPlannerPort(session, KEYS, "fx", timeout_s=20.0, retries=0, outcome_timeout_s=20.0)
        accepted = 0
        try:
            for t, fix, frame in _episode():
                assert est.update(t, fix).mean.tolist() == local_est.update(t, fix).mean.tolist()
                remote, local = port.integrate(frame), local_plan.integrate(frame)
                assert remote is not None, port.fusion
                assert_outcomes_identical(_without_time(remote), _without_time(local))
                accepted += local.pose_measurement is not None
                # The outcome is final: the estimator already holds the frame's registration.
                after, ref = est.belief_at(t), local_est.belief_at(t)
                assert after.mean.tolist() == ref.mean.tolist() and after.cov.tolist() == ref.cov.tolist()
                assert after.pose_tracking == ref.pose_tracking
        finally:
            port.close()
            est.close()
    assert accepted >= 2, "the episode must register frames for this test to mean anything"
    assert port.fusion["received"] == 6 and port.fusion["timeout"] == 0
    assert port.fusion.get("pose.confirmed") == accepted and port.fusion.get("pose.none") == 6 - accepted
    assert node.counters["fusion.published"] == 6 and node.counters["pose.confirmed"] == accepted


class _FakePlanner:
    """A planner's token and depth subscriber; ``answer(seq)`` says what to publish for each frame."""

    def __init__(self, session: Any, answers: dict[int, list[bytes]]) -> None:
        self.session, self.answers = session, answers
        self.frames: queue.Queue[Any] = queue.Queue()
        self.token = session.liveliness().declare_token(KEYS.alive("planner", "fake"))
        self.sub = session.declare_subscriber(
            KEYS.depth("*"), lambda s: self.frames.put(s.payload.to_bytes())
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                frame = codecs.decode_depth(self.frames.get(timeout=0.05))
            except queue.Empty:
                continue
            for payload in self.answers.get(frame.seq, []):
                self.session.put(KEYS.fusion("r9"), payload, encoding=FUSION_ENCODING)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.sub.undeclare()
        self.token.undeclare()


def test_timeouts_drops_stale_and_malformed_outcomes_are_counted(endpoint: str) -> None:
    T = planar_T(0.1, 0.2, 0.3)
    reg = RegistrationResult(np.array([0.1, 0.2, 0.3]), np.eye(3) * 1e-4, 0.9, 0.003, 5, 2.0, 800, 700)
    good = FusionOutcome(IntegrateStats(1, 2, 3, 4, 5, 6), T, reg)
    answers = {
        0: [
            b"not json",
            encode_fusion(fusion_msg("r9", 7, 0.0, good)),
            encode_fusion(dropped_msg("r9", 0, 0.0, "no_belief")),
        ],
        # 1: nothing (a timeout); 2: an earlier time with the right seq first, then the outcome itself
        2: [
            encode_fusion(fusion_msg("r9", 2, 1.5, good)),
            encode_fusion(fusion_msg("r9", 2, 2.0, good, "confirmed", 4)),
        ],
    }
    frame = DepthFrame(
        t_s=0.0,
        depth_m=np.ones((4, 4), dtype=np.float32),
        K=np.array([[2.0, 0, 1.5], [0, 2.0, 1.5], [0, 0, 1]]),
        T_world_cam=np.eye(4),
    )
    with open_session(ZenohSettings(listen=(endpoint,))) as planner_side:
        fake = _FakePlanner(planner_side, answers)
        with open_session(ZenohSettings(connect=(endpoint,))) as session:
            port = ZenohPlannerPort(session, KEYS, "r9", timeout_s=5.0, retries=0, outcome_timeout_s=1.0)
            try:
                assert port.presence.wait_alive(5.0)
                assert port.integrate(frame) is None
                assert port.fusion["malformed"] == 1 and port.fusion["dropped"] == 1
                t0 = time.monotonic()
                assert port.integrate(dataclasses.replace(frame, t_s=1.0, seq=1)) is None
                assert port.fusion["timeout"] == 1 and time.monotonic() - t0 >= 1.0
                out = port.integrate(dataclasses.replace(frame, t_s=2.0, seq=2))
                assert_outcomes_identical(out, good)
                assert port.fusion["received"] == 2 and port.fusion.get("pose.confirmed") == 1
            finally:
                port.close()
                fake.close()


def test_the_outcome_of_a_posed_frame_waits_for_its_belief(endpoint: str) -> None:
    got: queue.Queue[Any] = queue.Queue()
    reg = RegistrationResult(np.array([0.1, 0.2, 0.3]), np.eye(3) * 1e-4, 0.9, 0.003, 5, 2.0, 800, 700)
    posed = FusionOutcome(IntegrateStats(1, 2, 3, 4, 5, 6), planar_T(0.1, 0.2, 0.3), reg)
    plain = dataclasses.replace(posed, registration=None)
    with open_session(ZenohSettings(listen=(endpoint,))) as listener:
        sub = listener.declare_subscriber(
            KEYS.fusion("r1"), lambda s: got.put(decode_fusion(s.payload.to_bytes()))
        )
        node = PlannerNode(ZenohSettings(connect=(endpoint,)), node_id="p7", registration=REG_ON)
        with open_session(node.settings) as session:
            node.link.session = session
            robot = node.frames.new_robot("r1")
            time.sleep(0.3)  # matched
            frames = [
                DepthFrame(
                    t_s=float(k),
                    depth_m=np.ones((2, 2), np.float32),
                    K=np.eye(3),
                    T_world_cam=np.eye(4),
                    seq=k,
                )
                for k in range(5)
            ]
            node.poses.frame_fused("r1", "t3", robot, frames[0], plain)
            first = got.get(timeout=5.0)
            assert (first.seq, first.pose_status, first.pose_seq, first.source) == (0, "none", None, "p7")

            node.poses.frame_fused("r1", "t3", robot, frames[1], posed)
            with pytest.raises(queue.Empty):
                got.get(timeout=0.3)  # held until the estimator's belief names the pose
            node.poses.confirmed("t3", ("pose", 1.0, 0))
            confirmed = got.get(timeout=5.0)
            assert (confirmed.seq, confirmed.pose_status, confirmed.pose_seq) == (1, "confirmed", 0)

            node.poses.pose_wait_s = 0.05
            node.poses.frame_fused("r1", "t3", robot, frames[2], posed)
            node.poses.expire(time.monotonic() + 0.1)  # the loop's sweep, past the wait
            late = got.get(timeout=5.0)
            assert (late.seq, late.pose_status, late.pose_seq) == (2, "unconfirmed", 1)

            node.poses.pose_wait_s = 30.0
            node.poses.frame_fused("r1", "t3", robot, frames[3], posed)
            node.poses.frame_fused("r1", "t3", robot, frames[4], posed)  # awaited instead of frame 3's pose
            superseded = got.get(timeout=5.0)
            assert (superseded.seq, superseded.pose_status) == (3, "unconfirmed")
            assert node.counters["pose.superseded"] == 1 and node.poses.pending("t3", time.monotonic())
            assert node.counters["fusion.published"] == 4 and node.counters["pose.unconfirmed"] == 1
        sub.undeclare()


def test_pose_wait_is_a_planner_node_value_with_a_flag() -> None:
    from bridge.cli import parse_args
    from bridge.cli.planner import with_node_flags
    from bridge.errors import SettingsError

    assert PlannerNodeConfig().pose_wait_s == 1.0
    _, args = parse_args(["planner", "--pose-wait", "0.25"])
    assert with_node_flags(PlannerNodeConfig(), args).pose_wait_s == 0.25
    _, args = parse_args(["planner"])
    assert with_node_flags(PlannerNodeConfig(pose_wait_s=3.0), args).pose_wait_s == 3.0  # the file's value
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(SettingsError, match="pose_wait_s"):
            PlannerNodeConfig(pose_wait_s=bad)
