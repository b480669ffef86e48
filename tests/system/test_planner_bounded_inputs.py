"""Bounded inputs of the planner service with real estimator and planner processes on loopback:
a flood of 108 maximum-size (16 MB) depth frames keeps the planner's memory bounded and another
robot's plan is answered meanwhile; a payload over the limit is refused from its length, and a
400 MB one is dropped by the transport unassembled: neither leaves a copy behind. Memory is read
from the planner process's /proc status (VmRSS, VmHWM)."""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from system_payloads import synthetic_frame

from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
from bridge.wire import codecs
from mapping import DepthFrame
from mapping.geometry import planar_T
from sim.ports import PlanRequest

pytestmark = [pytest.mark.system, pytest.mark.timeout(240)]

MB = 1024 * 1024


def _mem_mb(pid: int) -> dict[str, float]:
    """VmRSS and VmHWM (peak) of ``pid`` in MiB."""
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(value.split()[0]) / 1024.0
    return out


def _max_size_frame(t_s: float) -> bytes:
    """A valid frame just under the 16 MiB limit (2040 x 2048 float32), a plane 1.7 m ahead."""
    from mapping.camera import Camera

    h, w = 2040, 2048
    cam = Camera()
    K = np.array([[1774.0, 0.0, w / 2], [0.0, 1774.0, h / 2 - 1], [0.0, 0.0, 1.0]])
    depth = np.zeros((h, w), dtype=np.float32)
    depth[h // 2 - 300 : h // 2 + 300, w // 2 - 300 : w // 2 + 300] = 1.7
    T = planar_T(0.0, -1.7, np.pi / 2) @ cam.T_base_cam
    payload = codecs.encode_depth(DepthFrame(t_s=t_s, depth_m=depth, K=K, T_world_cam=T, seq=0))
    assert 15 * MB < len(payload) <= codecs.MAX_DEPTH_BYTES
    return payload


def _request() -> PlanRequest:
    return PlanRequest(
        t_s=2.0, dt_s=1.0, robot_pose=(0.5, -1.7, np.pi / 2), limits=(1.0, 1.6), rng_seed=3, policy="tracking"
    )


def _start(services, probe_factory):  # type: ignore[no-untyped-def]
    e_ep = services.start_service("estimator", "estimator", "--node-id", "e0").endpoints[0]
    planner = services.start_service("planner", "planner", "--connect", e_ep, "--node-id", "p0")
    probe = probe_factory([e_ep, planner.endpoints[0]])
    assert probe.wait_alive("estimator") and probe.wait_alive("planner")
    for robot in ("flood", "calm"):
        est = ZenohEstimatorPort(probe.session, probe.keys, robot, timeout_s=10.0)
        for k in range(3):
            est.update(float(k), np.array([0.5 * k, 0.0]))
        est.close()
    return planner, probe


def test_a_flood_of_max_size_frames_keeps_memory_bounded_and_others_answered(services, probe_factory) -> None:
    planner, probe = _start(services, probe_factory)
    calm = ZenohPlannerPort(probe.session, probe.keys, "calm", timeout_s=60.0, retries=0)
    calm.integrate(synthetic_frame(t_s=2.0, object_xy=(1.0, 0.0)))
    calm.plan(_request())  # warm: the calm robot's map exists before the flood
    base = _mem_mb(planner.pid)  # type: ignore[arg-type]

    pub = probe.session.declare_publisher(
        probe.keys.depth("flood"), congestion_control=zenoh.CongestionControl.BLOCK
    )
    n_flood, sent = 108, []
    payload = bytearray(_max_size_frame(2.0))
    seq_at = 16  # the i64 seq of the depth header (magic, version, reserved, height, width, seq, ...)
    struct.pack_into("<q", payload, seq_at, 7)
    assert codecs.decode_depth(bytes(payload)).seq == 7

    def flood() -> None:
        for i in range(n_flood):  # the same view, each its own seq (a seq seen twice is a duplicate)
            struct.pack_into("<q", payload, seq_at, i)
            pub.put(bytes(payload))
            sent.append(time.monotonic())

    thread = threading.Thread(target=flood, daemon=True)
    t0 = time.monotonic()
    thread.start()
    while len(sent) < 20 and time.monotonic() - t0 < 60.0:
        time.sleep(0.05)  # the flood is well under way
    t_plan = time.monotonic()
    calm.integrate(synthetic_frame(t_s=2.0, object_xy=(1.0, 0.0), seq=1))
    result = calm.plan(_request())  # waits for its frame (frames=2), then answered
    waited = time.monotonic() - t_plan
    thread.join(120.0)
    assert not thread.is_alive() and len(sent) == n_flood
    flood_done = time.monotonic() - t0
    status = probe.status(
        "planner",
        "p0",
        timeout_s=60.0,
        until=lambda s: (
            s["robots"].get("flood", {}).get("frames_handled", 0) == n_flood
            and s["robots"]["flood"]["pending"] == 0
        ),
    )
    mem = _mem_mb(planner.pid)  # type: ignore[arg-type]
    c = status["counters"]
    assert not result.degraded and status["robots"]["calm"]["frames_fused"] == 2
    # The calm robot's plan did not wait for the flood (it used to time out after 30 s).
    assert waited < flood_done, (waited, flood_done)
    # Most of the flood was dropped unfused (oldest first), every frame accounted for.
    assert c["depth.dropped_stale"] > 0
    assert c["depth.dropped_stale"] + c["depth.fused"] == n_flood + 2  # + the calm robot's two frames
    # Memory: what waits is bounded (32 MiB per robot); the peak stays far from 108 x 16 MB.
    grown = mem["VmHWM"] - base["VmRSS"]
    print(f"planner memory (MiB): before {base}, after {mem}; calm plan waited {waited:.2f} s")
    assert grown < 900.0, (base, mem)
    assert planner.running()
    calm.close()


def test_oversized_payloads_are_refused_and_leave_no_copy(services, probe_factory) -> None:
    planner, probe = _start(services, probe_factory)
    base = _mem_mb(planner.pid)  # type: ignore[arg-type]
    block = zenoh.CongestionControl.BLOCK
    pub = probe.session.declare_publisher(probe.keys.depth("big"), congestion_control=block)
    # Over the 16 MiB limit: refused from its length by the planner (counted), never copied.
    pub.put(bytes(20 * MB))
    status = probe.status(
        "planner", "p0", timeout_s=60.0, until=lambda s: s["counters"].get("depth.rejected.too_large", 0) >= 1
    )
    # 400 MB: over twice the limit, dropped by the planner's transport before it is reassembled.
    pub.put(bytes(400 * MB))
    pub.put(bytes(20 * MB))  # the link is still up: this one arrives (and is refused)
    status = probe.status(
        "planner", "p0", timeout_s=60.0, until=lambda s: s["counters"].get("depth.rejected.too_large", 0) >= 2
    )
    assert status["counters"]["depth.rejected.too_large"] == 2
    assert "big" not in status["robots"]  # refused before anything was made of it
    time.sleep(1.0)
    mem = _mem_mb(planner.pid)  # type: ignore[arg-type]
    print(f"planner memory (MiB): before {base}, after {mem}")
    # No copy kept (it used to keep 819 MB after a 400 MB payload).
    assert mem["VmHWM"] - base["VmRSS"] < 200.0, (base, mem)
    calm = ZenohPlannerPort(probe.session, probe.keys, "calm", timeout_s=30.0, retries=0)
    calm.integrate(synthetic_frame(t_s=2.0, object_xy=(1.0, 0.0)))
    assert not calm.plan(_request()).degraded  # and the service plans as before
    calm.close()
