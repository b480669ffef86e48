"""Planner-ingest benchmark: plan latency while the planner service fuses a camera-rate depth stream.

Real ``mua-nbv estimator`` and ``mua-nbv planner`` processes on loopback (shared memory off); this
process is the robot. Stages:

- ``plan(mc) idle, same map``: plan queries of one robot (default planner, N = 40), nothing else
  arriving: the map does not change between them, so the planner reuses its ellipsoid proxy;
- ``plan(mc) idle, new frame before each``: one frame published and fused (given 0.2 s) before each
  query, so every plan refits the proxy on a changed map: what a plan costs while frames keep coming;
- ``plan(mc) ingesting 30fps 640x480``: the same queries while a thread of this process publishes
  640x480 depth frames (1.2 MB) at 30 fps for the same robot. Plans carry no ``frames=`` count
  (a stream is not an episode), so a plan is due at once and goes ahead of the queued frames; the
  planner fuses one frame per pass of its loop and, when frames come faster than it fuses them,
  drops the oldest waiting (``depth.dropped_stale``): the latest frames win. The row reports the
  frames published, fused and dropped while it ran.

Speed figures belong here, never in tests; the machine is shared, so runs are noisy.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bridge.tools.procs import ServiceProcess, bridge_command
from mua_bench.bridge import latency_row

FPS = 30.0


def _vga_frame(t_s: float, seq: int) -> Any:
    """A flat 0.6 m square 1.7 m in front of a 640x480 camera (VGA intrinsics)."""
    from mapping import DepthFrame
    from mapping.camera import Camera
    from mapping.geometry import planar_T

    cam = Camera(width=640, height=480, fx=554.38, fy=554.38, cx=320.0, cy=239.0)
    depth = np.zeros((cam.height, cam.width), dtype=np.float32)
    half = int(0.3 / 1.7 * cam.fx)
    depth[int(cam.cy) - half : int(cam.cy) + half, int(cam.cx) - half : int(cam.cx) + half] = 1.7
    T = planar_T(0.5 * t_s, -1.7, math.pi / 2) @ cam.T_base_cam
    return DepthFrame(t_s=t_s, depth_m=depth, K=cam.K, T_world_cam=T, seq=seq)


class _Frames:
    """The same view over and over, each with the next ``seq`` (the planner refuses a seq it already
    accepted from a robot); thread-safe: ``itertools.count`` is atomic under the GIL."""

    def __init__(self, frame: Any) -> None:
        self.frame = frame
        self._seqs = itertools.count()

    def next_payload(self) -> bytes:
        from bridge.wire import codecs

        return codecs.encode_depth(dataclasses.replace(self.frame, seq=next(self._seqs)))


class _Stream:
    """Publishes the next frame of ``frames`` at ``FPS`` (a bounded thread, stopped by ``stop``)."""

    def __init__(self, session: Any, key: str, frames: _Frames) -> None:
        self.pub = session.declare_publisher(key)
        self.frames = frames
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> _Stream:
        self._thread.start()
        return self

    def _run(self) -> None:
        t_next = time.monotonic()
        while not self._stop.is_set():
            self.pub.put(self.frames.next_payload())
            self.sent += 1
            t_next += 1.0 / FPS
            self._stop.wait(max(0.0, t_next - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.pub.undeclare()


def _planner_counters(session: Any, keys: Any) -> dict[str, int]:
    import json
    import queue

    got: queue.Queue[Any] = queue.Queue()
    sub = session.declare_subscriber(keys.status("planner", "p0"), got.put)
    try:
        return dict(json.loads(got.get(timeout=5.0).payload.to_bytes())["counters"])
    finally:
        sub.undeclare()


def _settled_counters(session: Any, keys: Any, timeout_s: float = 15.0) -> dict[str, int]:
    """The planner's counters once two statuses in a row agree on every depth counter (bounded)."""
    deadline = time.monotonic() + timeout_s
    last = _planner_counters(session, keys)
    while time.monotonic() < deadline:
        now = _planner_counters(session, keys)
        if {k: v for k, v in now.items() if k.startswith("depth.")} == {
            k: v for k, v in last.items() if k.startswith("depth.")
        }:
            return now
        last = now
    return last


def _left_otherwise(before: dict[str, int], after: dict[str, int]) -> int:
    """Frames the planner counted as neither fused nor dropped stale (e.g. no belief in time), between two
    status snapshots."""
    keys = [
        k
        for k in after
        if k.startswith(("depth.dropped_", "depth.rejected", "depth.fuse_failed"))
        and k != "depth.dropped_stale"
    ]
    return sum(after[k] - before.get(k, 0) for k in keys)


def _measure(n: int, warmup: int, workdir: Path) -> tuple[dict[str, list[float]], dict[str, Any]]:
    from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
    from bridge.net.session import ZenohSettings, open_session
    from bridge.tools.sim_node import wait_for_services
    from planner import PlanRequest

    prefix = f"muaingest{int(time.time() * 1000) % 10**9}"
    est = ServiceProcess(
        "estimator",
        bridge_command("estimator", "--listen", "tcp/127.0.0.1:0", "--prefix", prefix),
        workdir / "estimator.log",
        ready_file=workdir / "estimator.ready",
    )
    pln: ServiceProcess | None = None
    try:
        est.start()
        e_ep = est.wait_ready(30.0)[0]
        argv = ["planner", "--listen", "tcp/127.0.0.1:0", "--connect", e_ep, "--prefix", prefix]
        pln = ServiceProcess(
            "planner",
            bridge_command(*argv, "--node-id", "p0"),
            workdir / "planner.log",
            ready_file=workdir / "p.ready",
        )
        pln.start()
        p_ep = pln.wait_ready(30.0)[0]
        settings = ZenohSettings(connect=(e_ep, p_ep), prefix=prefix)
        samples: dict[str, list[float]] = {"idle": [], "idle_new_frame": [], "ingesting": []}
        stats: dict[str, Any] = {}
        with open_session(settings) as session:
            wait_for_services(session, settings, 30.0)
            robot = "cam"
            est_port = ZenohEstimatorPort(session, settings.keys, robot, timeout_s=10.0)
            for k in range(3):
                est_port.update(float(k), np.array([0.5 * k, 0.0]))
            plan = ZenohPlannerPort(session, settings.keys, robot, timeout_s=30.0, retries=0)
            frames = _Frames(_vga_frame(2.0, 0))
            # A few frames first, so the map has something to cluster; their count stays out of the plans.
            seed = _Stream(session, settings.keys.depth(robot), frames).start()
            time.sleep(1.0)
            seed.stop()

            def one(i: int) -> float:
                req = PlanRequest(
                    t_s=2.0,
                    dt_s=1.0,
                    robot_pose=(1.0, -1.7, math.pi / 2),
                    limits=(1.0, math.pi / 2),
                    rng_seed=i,
                )
                t0 = time.perf_counter()
                plan.plan(req)
                return 1e3 * (time.perf_counter() - t0)

            for i in range(warmup):
                one(i)
            samples["idle"] = [one(i) for i in range(n)]
            pub = session.declare_publisher(settings.keys.depth(robot))
            for i in range(n):
                pub.put(frames.next_payload())
                time.sleep(0.2)  # fused (a VGA frame takes ~20-40 ms here) before the plan is timed
                samples["idle_new_frame"].append(one(i))
            pub.undeclare()
            before = _settled_counters(session, settings.keys)  # every earlier frame handled
            stream = _Stream(session, settings.keys.depth(robot), frames).start()
            t0 = time.monotonic()
            try:
                time.sleep(0.5)  # the stream is running before the first timed plan
                samples["ingesting"] = [one(i) for i in range(n)]
            finally:
                stream.stop()
                elapsed = time.monotonic() - t0
            # the last frames are handled (bounded: a loaded machine takes longer) and a status is out
            deadline = time.monotonic() + 30.0
            while True:
                after = _planner_counters(session, settings.keys)
                fused = after.get("depth.fused", 0) - before.get("depth.fused", 0)
                dropped = after.get("depth.dropped_stale", 0) - before.get("depth.dropped_stale", 0)
                other = _left_otherwise(before, after)  # no belief in time, refused, failed: counted
                received = after.get("depth.received", 0) - before.get("depth.received", 0)
                # a put under congestion may never reach the planner (zenoh drops it): count from receipt
                if fused + dropped + other >= received >= stream.sent or time.monotonic() > deadline:
                    break
            stats = {
                "frames_sent": stream.sent,
                "frames_fused": fused,
                "frames_dropped_stale": dropped,
                "frames_left_otherwise": other,
                "frames_received": received,
                "fused_fps": round(fused / elapsed, 1),
            }
            est_port.close()
            plan.close()
        return samples, stats
    finally:
        for proc in (pln, est):
            if proc is not None:
                proc.stop()


def run(quick: bool = False) -> dict[str, Any]:
    n, warmup = (5, 1) if quick else (200, 5)
    with tempfile.TemporaryDirectory(prefix="mua-bench-ingest-") as tmp:
        samples, stats = _measure(n, warmup, Path(tmp))
    p90 = {k: float(np.percentile(v, 90)) for k, v in samples.items()}
    same = latency_row("plan(mc) idle, same map", samples["idle"], p90_ms=p90["idle"])
    idle = latency_row(
        "plan(mc) idle, new frame before each", samples["idle_new_frame"], p90_ms=p90["idle_new_frame"]
    )
    busy = latency_row(
        "plan(mc) ingesting 30fps 640x480", samples["ingesting"], p90_ms=p90["ingesting"], **stats
    )
    busy["p99_vs_idle"] = round(busy["p99_ms"] / idle["p99_ms"], 2)
    busy["p90_vs_idle"] = round(busy["p90_ms"] / idle["p90_ms"], 2)
    notes = [
        "estimator and planner are real processes, this process is the robot; loopback, shared memory off",
        "plans carry no frames= count: each is due at once and goes ahead of queued frames; one frame is "
        "fused per pass of the planner's loop, the oldest waiting dropped past the per-robot bound",
        "p99_vs_idle: ingesting p99 / p99 of the idle plans with a new frame before each (target <= 2); "
        "the machine is shared (noisy)",
    ]
    return {"name": "planner-ingest", "rows": [same, idle, busy], "notes": notes}
