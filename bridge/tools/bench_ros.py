"""``mua-nbv bench ros``: what the native ROS 2 node adds, side by side with the Zenoh-only path, one run.

A real estimator process and a real ``mua-nbv ros --rmw dds`` process (Fast DDS, a ROS_DOMAIN_ID of
this run); this process is the drone twice over: an rclpy node publishing ``PointStamped`` to the node
and reading ``Odometry`` back over ROS 2, and a Zenoh session putting the same fixes (another target)
on our key and reading the estimator's ``odom`` key. Latency = fix published -> its ``Odometry``
received (matched by stamp), at 10 Hz and 100 Hz. Fixes the estimator coalesces (it folds fixes that
queue up while it works into one update) have no ``Odometry`` of their own: ``n`` counts the answered.
Needs the ``ros`` extra.
"""

from __future__ import annotations

import os
import queue
import struct
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

from bridge.tools.bench import latency_row
from bridge.tools.procs import ServiceProcess, bridge_command

_STAMP = struct.Struct("<iI")  # the header stamp right after the 4-byte CDR encapsulation


def _stamp_ms(cdr: bytes) -> int:
    """The header stamp in whole ms (fixes are >= 10 ms apart; ns would differ by rounding)."""
    sec, nsec = _STAMP.unpack_from(cdr, 4)
    return round((sec * 1_000_000_000 + nsec) / 1e6)


def _run_path(
    publish: Any, received: queue.Queue[tuple[int, float]], rate_hz: float, n: int, t0_s: float
) -> list[float]:
    """Publish ``n`` fixes at ``rate_hz`` (stamps from ``t0_s``); latencies (ms) of those answered."""
    sent: dict[int, float] = {}
    period = 1.0 / rate_hz
    start = time.perf_counter()
    for i in range(n):
        t_s = t0_s + i * period
        sent[round(t_s * 1e3)] = time.perf_counter()
        publish(t_s, 0.5 * i * period)
        time.sleep(max(0.0, start + (i + 1) * period - time.perf_counter()))
    out: list[float] = []
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        try:
            ns, t_recv = received.get(timeout=0.2)
        except queue.Empty:
            if len(out) >= n:
                break
            continue
        if ns in sent:
            out.append(1e3 * (t_recv - sent.pop(ns)))
    return out


def _measure(workdir: Path, quick: bool) -> dict[str, list[float]]:
    import rclpy
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Odometry

    from bridge.nodes.session import ZenohSettings, open_session
    from bridge.wire import ros as ros_msgs
    from bridge.wire.codecs import POSITION_CDR_ENCODING

    os.environ["ROS_DOMAIN_ID"] = str(1 + uuid.uuid4().int % 200)
    prefix = f"muarosb{int(time.time() * 1000) % 10**9}"
    cfg = workdir / "ros.toml"
    cfg.write_text('[ros]\ntargets = ["viaros"]\nrobots = []\n')
    est = ServiceProcess(
        "estimator",
        bridge_command("estimator", "--listen", "tcp/127.0.0.1:0", "--prefix", prefix),
        workdir / "estimator.log",
        ready_file=workdir / "e.ready",
    )
    node: ServiceProcess | None = None
    ctx = rclpy.Context()
    try:
        est.start()
        e_ep = est.wait_ready(30.0)[0]
        node = ServiceProcess(
            "ros",
            bridge_command(
                "ros",
                "--rmw",
                "dds",
                "--listen",
                "tcp/127.0.0.1:0",
                "--connect",
                e_ep,
                "--prefix",
                prefix,
                "--config",
                str(cfg),
            ),
            workdir / "ros.log",
            ready_file=workdir / "r.ready",
        )
        node.start()
        node.wait_ready(30.0)
        rclpy.init(context=ctx)
        rnode = rclpy.create_node("bench_drone", context=ctx)
        ros_got: queue.Queue[tuple[int, float]] = queue.Queue()
        z_got: queue.Queue[tuple[int, float]] = queue.Queue()
        root = f"/{prefix}/v1/target"
        pub = rnode.create_publisher(PointStamped, f"{root}/viaros/position", 100)
        rnode.create_subscription(
            Odometry,
            f"{root}/viaros/odom",
            lambda raw: ros_got.put((_stamp_ms(raw), time.perf_counter())),
            100,
            raw=True,
        )
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(rnode)
        threading.Thread(target=ex.spin, daemon=True).start()

        def ros_pub(t_s: float, x: float) -> None:
            pub.publish(ros_msgs.encode_point_stamped(t_s, x, 0.0))  # our CDR, published raw

        out: dict[str, list[float]] = {}
        with open_session(ZenohSettings(connect=(e_ep,), prefix=prefix)) as session:
            keys = ZenohSettings(prefix=prefix).keys
            sub = session.declare_subscriber(
                keys.odom("viazenoh"),
                lambda s: z_got.put((_stamp_ms(s.payload.to_bytes()), time.perf_counter())),
            )

            def z_pub(t_s: float, x: float) -> None:
                session.put(
                    keys.position("viazenoh"),
                    ros_msgs.encode_point_stamped(t_s, x, 0.0),
                    encoding=POSITION_CDR_ENCODING,
                )

            deadline = time.monotonic() + 20.0
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)
            for name, fn, got in (("ros", ros_pub, ros_got), ("zenoh", z_pub, z_got)):
                _run_path(fn, got, 10.0, 10, 0.0)  # warm-up: the first update of a target is slow
                t0 = 10.0
                for rate, n in ((10.0, 20 if quick else 100), (100.0, 50 if quick else 1000)):
                    out[f"{name}@{rate:g}"] = _run_path(fn, got, rate, n, t0)
                    t0 += n / rate + 5.0
            sub.undeclare()
        ex.shutdown(timeout_sec=2.0)
        rnode.destroy_node()
        return out
    finally:
        if ctx.ok():
            ctx.shutdown()
        for proc in (node, est):
            if proc is not None:
                proc.stop()


def _measure_depth(workdir: Path, quick: bool) -> dict[str, Any]:
    """30 fps 640x480 depth: ROS 2 triples through the node vs our depth key, publish -> fusion outcome."""
    import json

    import numpy as np
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, Image

    from bridge.clients import ZenohEstimatorPort
    from bridge.nodes.session import ZenohSettings, open_session
    from bridge.tools.bench_ingest import FPS, _vga_frame
    from bridge.tools.sim_node import wait_for_services
    from bridge.wire.codecs import DEPTH_ENCODING, encode_depth
    from bridge.wire.ros_sensors import depth_frame_to_ros

    prefix = f"muarosd{int(time.time() * 1000) % 10**9}"
    cfg = workdir / "ros_depth.toml"
    cfg.write_text(
        '[ros]\ntargets = []\nrobots = ["viaros"]\nmax_image_bytes = 4000000\ndepth_reliable = true\n'
    )
    procs: list[ServiceProcess] = []
    ctx = rclpy.Context()

    def start(name: str, *argv: str) -> str:
        p = ServiceProcess(
            name,
            bridge_command(*argv, "--listen", "tcp/127.0.0.1:0", "--prefix", prefix),
            workdir / f"{name}.log",
            ready_file=workdir / f"{name}.ready",
        )
        procs.append(p)
        p.start()
        return p.wait_ready(30.0)[0]

    try:
        e_ep = start("estimator_d", "estimator")
        p_ep = start("planner_d", "planner", "--connect", e_ep, "--node-id", "p0")
        start("ros_d", "ros", "--rmw", "dds", "--connect", e_ep, "--connect", p_ep, "--config", str(cfg))
        settings = ZenohSettings(connect=(e_ep, p_ep), prefix=prefix)
        rclpy.init(context=ctx)
        rnode = rclpy.create_node("bench_robot", context=ctx)
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        root = f"/{prefix}/v1/robot/viaros/depth"
        pubs = [
            rnode.create_publisher(t, f"{root}/{part}", qos)
            for part, t in (("camera_info", CameraInfo), ("camera_pose", PoseStamped), ("image", Image))
        ]
        got: queue.Queue[tuple[str, int, float]] = queue.Queue()
        n = 30 if quick else 150
        with open_session(settings) as session:
            wait_for_services(session, settings, 30.0)
            for rid in ("viaros", "viazenoh"):
                est = ZenohEstimatorPort(session, settings.keys, rid, timeout_s=10.0)
                for k in range(int(n / FPS * 10) + 12):
                    est.update(0.1 * k, np.array([0.05 * k, 0.0]))
                est.close()

            def on_outcome(sample: Any) -> None:  # zenoh thread: the outcome's robot, time, arrival
                m = json.loads(sample.payload.to_bytes())
                got.put((m["robot_id"], round(m["t"] * 1e3), time.perf_counter()))

            subs = [
                session.declare_subscriber(settings.keys.fusion(r), on_outcome)
                for r in ("viaros", "viazenoh")
            ]
            deadline = time.monotonic() + 20.0
            while any(p.get_subscription_count() == 0 for p in pubs) and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)
            sent: dict[tuple[str, int], float] = {}
            start_t = time.perf_counter()
            for k in range(n):
                frame = _vga_frame(k / FPS, k)
                parts = depth_frame_to_ros(frame)
                for pub, payload in zip(pubs, (parts[1], parts[2], parts[0]), strict=True):
                    if pub is pubs[-1]:
                        sent[("viaros", round(frame.t_s * 1e3))] = time.perf_counter()
                    pub.publish(payload)
                sent[("viazenoh", round(frame.t_s * 1e3))] = time.perf_counter()
                session.put(settings.keys.depth("viazenoh"), encode_depth(frame), encoding=DEPTH_ENCODING)
                time.sleep(max(0.0, start_t + (k + 1) / FPS - time.perf_counter()))
            elapsed = time.perf_counter() - start_t
            lat: dict[str, list[float]] = {"viaros": [], "viazenoh": []}
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and sum(map(len, lat.values())) < 2 * n:
                try:
                    rid, t_ms, t_recv = got.get(timeout=0.5)
                except queue.Empty:
                    continue
                if (rid, t_ms) in sent:
                    lat[rid].append(1e3 * (t_recv - sent.pop((rid, t_ms))))
            for sub in subs:
                sub.undeclare()
        rnode.destroy_node()
        return {"lat": lat, "sent": n, "offered_fps": round(n / elapsed, 1)}
    finally:
        if ctx.ok():
            ctx.shutdown()
        for p in reversed(procs):
            p.stop()


def run(quick: bool = False) -> dict[str, Any]:
    from bridge.ros import RosExtraMissingError, load_rclpy

    try:
        load_rclpy()
    except RosExtraMissingError as exc:
        return {"name": "ros", "rows": [], "notes": [f"skipped: {exc}"]}
    with tempfile.TemporaryDirectory(prefix="mua-bench-ros-") as tmp:
        samples = _measure(Path(tmp), quick)
        depth = _measure_depth(Path(tmp), quick)
    rows = []
    for rate in ("10", "100"):
        for path, label in (
            ("zenoh", "Zenoh only: our key -> estimator -> odom key"),
            ("ros", "ROS 2: PointStamped -> native node -> estimator -> Odometry"),
        ):
            s = samples[f"{path}@{rate}"]
            rows.append(latency_row(f"{label} @ {rate} Hz", s) if s else {"stage": label, "n": 0})
    for rid, label in (
        ("viazenoh", "Zenoh only: 640x480 depth frame on our key -> fused"),
        ("viaros", "ROS 2: Image + CameraInfo + PoseStamped 640x480 -> native node -> fused"),
    ):
        s = depth["lat"][rid]
        extra = {"sent": depth["sent"], "offered_fps": depth["offered_fps"]}
        stage = f"{label} @ 30 fps"
        rows.append(latency_row(stage, s, **extra) if s else {"stage": stage, "n": 0, **extra})
    notes = [
        "depth: n = frames whose fusion outcome came back; the node runs with depth_reliable = true (a "
        "best-effort reader lost 29 of 30 1.2 MB images over Fast DDS here)",
        "one run; estimator and native node are real processes, this process is the drone on both paths",
        "ROS 2 path: Fast DDS (shared memory on one host) both ways, one Zenoh hop each way via the node",
        "n: fixes answered by their own Odometry (the estimator coalesces fixes queued behind an update)",
        "the machine is shared (noisy)",
    ]
    return {"name": "ros", "rows": rows, "notes": notes}
