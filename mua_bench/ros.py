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

from bridge.tools.procs import ServiceProcess, bridge_command
from mua_bench.bridge import latency_row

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


class _Bench:
    """The processes (estimator, planner, native node) and this process's rclpy node; ``close`` ends all."""

    def __init__(self, workdir: Path, tag: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        os.environ["ROS_DOMAIN_ID"] = str(1 + uuid.uuid4().int % 200)
        self.workdir, self.prefix = workdir, f"muaros{tag}{int(time.time() * 1000) % 10**9}"
        self.procs: list[ServiceProcess] = []
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(f"bench_{tag}", context=self.ctx)
        self._executor = SingleThreadedExecutor(context=self.ctx)
        self._executor.add_node(self.node)
        threading.Thread(target=self._executor.spin, daemon=True).start()

    def start(self, name: str, *argv: str) -> str:
        """``python -m bridge *argv`` on a free port; its endpoint once it is up."""
        p = ServiceProcess(
            name,
            bridge_command(*argv, "--listen", "tcp/127.0.0.1:0", "--prefix", self.prefix),
            self.workdir / f"{name}.log",
            ready_file=self.workdir / f"{name}.ready",
        )
        self.procs.append(p)
        p.start()
        return p.wait_ready(30.0)[0]

    def config(self, name: str, text: str) -> str:
        path = self.workdir / name
        path.write_text(text)
        return str(path)

    def close(self) -> None:
        self._executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        if self.ctx.ok():
            self.ctx.shutdown()
        for p in reversed(self.procs):
            p.stop()


def _wait_matched(pubs: list[Any], timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while any(p.get_subscription_count() == 0 for p in pubs) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)  # and the other direction


def _measure(workdir: Path, quick: bool) -> dict[str, list[float]]:
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import Odometry

    from bridge.net.session import ZenohSettings, open_session
    from bridge.wire import ros as ros_msgs
    from bridge.wire.codecs import POSITION_CDR_ENCODING

    b = _Bench(workdir, "b")
    try:
        e_ep = b.start("estimator", "estimator")
        cfg = b.config("ros.toml", '[ros]\ntargets = ["viaros"]\nrobots = []\n')
        b.start("ros", "ros", "--rmw", "dds", "--connect", e_ep, "--config", cfg)
        ros_got: queue.Queue[tuple[int, float]] = queue.Queue()
        z_got: queue.Queue[tuple[int, float]] = queue.Queue()
        root = f"/{b.prefix}/v1/target"
        pub = b.node.create_publisher(PointStamped, f"{root}/viaros/position", 100)
        b.node.create_subscription(
            Odometry,
            f"{root}/viaros/odom",
            lambda raw: ros_got.put((_stamp_ms(raw), time.perf_counter())),
            100,
            raw=True,
        )

        def ros_pub(t_s: float, x: float) -> None:
            pub.publish(ros_msgs.encode_point_stamped(t_s, x, 0.0))  # our CDR, published raw

        out: dict[str, list[float]] = {}
        with open_session(ZenohSettings(connect=(e_ep,), prefix=b.prefix)) as session:
            keys = ZenohSettings(prefix=b.prefix).keys
            sub = session.declare_subscriber(
                keys.odom("viazenoh"),
                lambda s: z_got.put((_stamp_ms(s.payload.to_bytes()), time.perf_counter())),
            )

            def z_pub(t_s: float, x: float) -> None:
                cdr = ros_msgs.encode_point_stamped(t_s, x, 0.0)
                session.put(keys.position("viazenoh"), cdr, encoding=POSITION_CDR_ENCODING)

            _wait_matched([pub])
            for name, fn, got in (("ros", ros_pub, ros_got), ("zenoh", z_pub, z_got)):
                _run_path(fn, got, 10.0, 10, 0.0)  # warm-up: the first update of a target is slow
                t0 = 10.0
                for rate, n in ((10.0, 20 if quick else 100), (100.0, 50 if quick else 1000)):
                    out[f"{name}@{rate:g}"] = _run_path(fn, got, rate, n, t0)
                    t0 += n / rate + 5.0
            sub.undeclare()
        return out
    finally:
        b.close()


def _seed_beliefs(session: Any, keys: Any, robots: tuple[str, ...], n_fixes: int) -> None:
    """Fixes (one every 0.1 s, 0.5 m/s along x) for each robot's target, so its frames can be placed."""
    import numpy as np

    from bridge.clients import ZenohEstimatorPort

    for rid in robots:
        est = ZenohEstimatorPort(session, keys, rid, timeout_s=10.0)
        for k in range(n_fixes):
            est.update(0.1 * k, np.array([0.05 * k, 0.0]))
        est.close()


def _collect(
    got: queue.Queue[tuple[str, int, float]], sent: dict[tuple[str, int], float], n: int
) -> dict[str, list[float]]:
    lat: dict[str, list[float]] = {"viaros": [], "viazenoh": []}
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and sum(map(len, lat.values())) < n:
        try:
            rid, t_ms, t_recv = got.get(timeout=0.5)
        except queue.Empty:
            continue
        if (rid, t_ms) in sent:
            lat[rid].append(1e3 * (t_recv - sent.pop((rid, t_ms))))
    return lat


def _stream(
    pubs: list[Any], session: Any, keys: Any, n: int, path: str
) -> tuple[dict[tuple[str, int], float], float]:
    """``n`` VGA frames at 30 fps on one path (``viaros``: the ROS 2 triple, ``viazenoh``: our depth key);
    when each was sent (by robot and ms stamp), and how long the stream took."""
    from bridge.wire.codecs import DEPTH_ENCODING, encode_depth
    from bridge.wire.ros_sensors import depth_frame_to_ros
    from mua_bench.ingest import FPS, _vga_frame

    sent: dict[tuple[str, int], float] = {}
    start_t = time.perf_counter()
    for k in range(n):
        frame = _vga_frame(k / FPS, k)
        if path == "viaros":
            image, info, pose = depth_frame_to_ros(frame)
            pubs[0].publish(info)
            pubs[1].publish(pose)
            sent[(path, round(frame.t_s * 1e3))] = time.perf_counter()
            pubs[2].publish(image)  # the image last: the triple is complete when it arrives
        else:
            sent[(path, round(frame.t_s * 1e3))] = time.perf_counter()
            session.put(keys.depth(path), encode_depth(frame), encoding=DEPTH_ENCODING)
        time.sleep(max(0.0, start_t + (k + 1) / FPS - time.perf_counter()))
    return sent, time.perf_counter() - start_t


def _measure_depth(workdir: Path, quick: bool) -> dict[str, Any]:
    """30 fps 640x480 depth: ROS 2 triples through the node vs our depth key, publish -> fusion outcome."""
    import json

    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import CameraInfo, Image

    from bridge.net.session import ZenohSettings, open_session
    from bridge.tools.sim_node import wait_for_services
    from mua_bench.ingest import FPS

    b = _Bench(workdir, "d")
    n = 30 if quick else 150
    try:
        e_ep = b.start("estimator_d", "estimator")
        p_ep = b.start("planner_d", "planner", "--connect", e_ep, "--node-id", "p0")
        cfg = b.config(
            "ros_d.toml",
            '[ros]\ntargets = []\nrobots = ["viaros"]\nmax_image_bytes = 4000000\ndepth_reliable = true\n',
        )
        b.start("ros_d", "ros", "--rmw", "dds", "--connect", e_ep, "--connect", p_ep, "--config", cfg)
        settings = ZenohSettings(connect=(e_ep, p_ep), prefix=b.prefix)
        qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        root = f"/{b.prefix}/v1/robot/viaros/depth"
        pubs = [
            b.node.create_publisher(t, f"{root}/{part}", qos)
            for part, t in (("camera_info", CameraInfo), ("camera_pose", PoseStamped), ("image", Image))
        ]
        got: queue.Queue[tuple[str, int, float]] = queue.Queue()

        def on_outcome(sample: Any) -> None:  # zenoh thread: the outcome's robot, time, arrival
            m = json.loads(sample.payload.to_bytes())
            got.put((m["robot_id"], round(m["t"] * 1e3), time.perf_counter()))

        with open_session(settings) as session:
            wait_for_services(session, settings, 30.0)
            _seed_beliefs(session, settings.keys, ("viaros", "viazenoh"), int(n / FPS * 10) + 12)
            subs = [
                session.declare_subscriber(settings.keys.fusion(r), on_outcome)
                for r in ("viaros", "viazenoh")
            ]
            _wait_matched(pubs)
            lat: dict[str, list[float]] = {}
            fps: dict[str, float] = {}
            for path in ("viazenoh", "viaros"):  # one after the other: each at the planner's 30 fps target
                sent, elapsed = _stream(pubs, session, settings.keys, n, path)
                lat[path] = _collect(got, sent, n)[path]
                fps[path] = round(n / elapsed, 1)
            for sub in subs:
                sub.undeclare()
        return {"lat": lat, "sent": n, "offered_fps": fps}
    finally:
        b.close()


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
        extra = {"sent": depth["sent"], "offered_fps": depth["offered_fps"][rid]}
        stage = f"{label} @ 30 fps"
        rows.append(latency_row(stage, s, **extra) if s else {"stage": stage, "n": 0, **extra})
    notes = [
        "depth: n = frames whose fusion outcome came back; the node runs with depth_reliable = true (a "
        "best-effort reader lost 29 of 30 1.2 MB images over Fast DDS here)",
        "depth: the two streams one after the other in the same run, each at 30 fps (the planner's "
        "target); the difference between the two rows is what the node adds",
        "one run; estimator and native node are real processes, this process is the drone on both paths",
        "ROS 2 path: Fast DDS (shared memory on one host) both ways, one Zenoh hop each way via the node",
        "n: fixes answered by their own Odometry (the estimator coalesces fixes queued behind an update)",
        "the machine is shared (noisy)",
    ]
    return {"name": "ros", "rows": rows, "notes": notes}
