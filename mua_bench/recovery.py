"""Recovery after kill -9, measured with real processes on loopback.

Run: ``python -m mua_bench.recovery --runs 5`` (``--service estimator|planner|both``).

- **estimator**: a 100 Hz replay (``--cache-s 60``, the whole file cached); the estimator is killed with
  -9 once it has received ``kill_at`` fixes and restarted at once on the same endpoint. Recovery time:
  from the kill to the first status of the new estimator showing it has again received everything the
  replay had published when it was killed. Lost: rows of the file the new estimator never received.
- **planner**: a planner with ``--state-dir`` fuses ``frames`` synthetic frames (checkpoint every 2),
  is killed with -9 and restarted on the same endpoint; one more frame is sent. Recovery time: from the
  kill to the status showing that frame fused on the restored map. Lost: frames fused before the kill
  that the restored map does not hold.

Prints one line per run and p50/p90 per service, plus the checkpoint cost per fused frame (the planner's
``checkpoint.ms`` and ``checkpoint.bytes`` over its ``checkpoint.saved``, and per frame).
"""

from __future__ import annotations

import argparse
import json
import queue
import statistics
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from bridge.net.session import ZenohSettings, open_session
from bridge.tools.procs import ServiceProcess, bridge_command


def _service(
    log_dir: Path, prefix: str, name: str, *args: str, listen: str = "tcp/127.0.0.1:0"
) -> ServiceProcess:
    p = ServiceProcess(
        name,
        bridge_command(*args, "--prefix", prefix, "--listen", listen),
        log_dir / f"{name}.log",
        ready_file=log_dir / f"{name}.{uuid.uuid4().hex[:6]}.ready",
    )
    p.start().wait_ready(60.0)
    return p


class _Statuses:
    def __init__(self, session: Any, key: str) -> None:
        self.q: queue.Queue[tuple[float, dict[str, Any]]] = queue.Queue()
        self.sub = session.declare_subscriber(
            key, lambda s: self.q.put((time.monotonic(), json.loads(s.payload.to_bytes())))
        )

    def until(self, pred: Any, timeout_s: float = 60.0) -> tuple[float, dict[str, Any]]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                t, s = self.q.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            if pred(s):
                return t, s
        raise TimeoutError("no matching status")


#: Seconds from each kill to the restarted process's ready file (its endpoint bound): the start-up share.
READY: list[float] = []


def _track_csv(path: Path, rows: int) -> None:
    rng = np.random.default_rng(0)
    noise = np.clip(rng.normal(0.0, 0.05, (rows, 2)), -0.1, 0.1)
    lines = ["t,x,y,sigma"] + [
        f"{k / 100.0!r},{float(0.005 * k + noise[k, 0])!r},{float(noise[k, 1])!r},0.1" for k in range(rows)
    ]
    path.write_text("\n".join(lines) + "\n")


def estimator_run(work: Path, rows: int = 2000, kill_at: int = 800) -> tuple[float, int]:
    """``(recovery s, fixes lost)`` of one kill -9 and restart of the estimator."""
    import subprocess

    prefix = f"muab{uuid.uuid4().hex[:8]}"
    csv = work / "track.csv"
    _track_csv(csv, rows)
    args = (
        "estimator",
        "--node-id",
        "e0",
        "--status-period",
        "0.1",
        "--queue-size",
        "4000",
        "--peer-wait",
        "0",
    )
    est = _service(work, prefix, "estimator", *args)
    ep = est.endpoints[0]
    with open_session(ZenohSettings(connect=(ep,), prefix=prefix)) as session:
        st = _Statuses(session, f"{prefix}/v1/status/estimator/e0")
        replay = subprocess.Popen(
            bridge_command(
                "replay",
                str(csv),
                "--target-id",
                "d",
                "--rate",
                "realtime",
                "--connect",
                ep,
                "--prefix",
                prefix,
                "--cache-s",
                "60",
                "--wait-subscriber",
                "10",
            ),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            got = lambda s: s.get("per_target", {}).get("d", {}).get("received", 0)  # noqa: E731
            _, s0 = st.until(lambda s: got(s) >= kill_at)
            t_kill = time.monotonic()
            est.kill9()
            had = got(s0)
            est = _service(work, prefix, "estimator", *args, listen=ep)
            READY.append(time.monotonic() - t_kill)
            t_ok, _ = st.until(lambda s: got(s) >= had)
            replay.wait(timeout=120)
            _, done = st.until(lambda s: got(s) >= rows and s["queued"] == 0, timeout_s=30.0)
            return t_ok - t_kill, rows - got(done)
        finally:
            if replay.poll() is None:
                replay.kill()
            est.stop(5.0)


def planner_run(work: Path, frames: int = 6) -> tuple[float, int, dict[str, int]]:
    """``(recovery s, frames lost, the killed planner's last counters)`` of one kill -9 and restart."""
    from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
    from mapping.camera import Camera
    from mapping.geometry import planar_T
    from sim.ports import DepthFrame

    prefix = f"muab{uuid.uuid4().hex[:8]}"
    cfg = work / "planner.toml"
    cfg.write_text("[planner_node]\ncheckpoint_frames = 2\ncheckpoint_s = 60.0\n")
    state = work / "state"
    est = _service(work, prefix, "estimator", "estimator", "--node-id", "e0")
    e_ep = est.endpoints[0]
    pargs = ("planner", "--connect", e_ep, "--node-id", "p0", "--state-dir", str(state), "--config", str(cfg))
    pl = _service(work, prefix, "planner", *pargs)
    p_ep = pl.endpoints[0]
    cam = Camera()
    depth = np.zeros((cam.height, cam.width), dtype=np.float32)  # a flat 0.6 m square 1.7 m ahead
    half, cy, cx = int(0.3 / 1.7 * cam.fx), int(cam.cy), int(cam.cx)
    depth[cy - half : cy + half, cx - half : cx + half] = 1.7
    T_world_cam = planar_T(0.0, -1.7, np.pi / 2) @ cam.T_base_cam
    with open_session(ZenohSettings(connect=(e_ep, p_ep), prefix=prefix)) as session:
        keys = ZenohSettings(prefix=prefix).keys
        st = _Statuses(session, f"{prefix}/v1/status/planner/p0")
        port_e = ZenohEstimatorPort(session, keys, "r", timeout_s=5.0)
        port_p = ZenohPlannerPort(session, keys, "r", 20.0, 0, outcome_timeout_s=0.0)
        fused = lambda s: s["robots"].get("r", {}).get("frames_fused", 0)  # noqa: E731

        def send(k: int) -> None:
            port_e.update(float(k), np.array([0.0, 0.0]))
            port_p.integrate(DepthFrame(t_s=float(k), depth_m=depth, K=cam.K, T_world_cam=T_world_cam, seq=k))

        try:
            port_p.presence.wait_alive(30.0)  # frames sent before the planner is seen would only be kept
            for k in range(frames):
                send(k)
            _, before = st.until(lambda s: fused(s) >= frames)
            t_kill = time.monotonic()
            pl.kill9()
            pl = _service(work, prefix, "planner", *pargs, listen=p_ep)
            READY.append(time.monotonic() - t_kill)
            st.until(lambda s: True)  # the new planner's first status: the probe's link to it is up
            send(frames)
            try:
                t_ok, after = st.until(lambda s: fused(s) >= fused(before) + 1, timeout_s=30.0)
            except TimeoutError:
                t_ok, after = st.until(lambda s: True)
            return t_ok - t_kill, max(0, fused(before) + 1 - fused(after)), before["counters"]
        finally:
            port_e.close()
            port_p.close()
            pl.stop(5.0)
            est.stop(5.0)


def checkpoint_cost(work: Path, writes: int = 20) -> tuple[float, float, float, int]:
    """``(encode ms, write ms, decode ms, bytes)`` medians for the default map after 24 views of a box."""
    from mapping import Camera, MapConfig, VoxelMap
    from mapping.checkpoint import decode, encode, write_atomic
    from mapping.geometry import planar_T

    cam, cfg = Camera(), MapConfig()
    m = VoxelMap.from_config(cfg)
    depth = np.zeros((cam.height, cam.width), dtype=np.float32)
    half, cy, cx = int(0.3 / 1.7 * cam.fx), int(cam.cy), int(cam.cx)
    depth[cy - half : cy + half, cx - half : cx + half] = 1.7
    for k in range(24):
        a = 2 * np.pi * k / 24
        T = planar_T(-1.7 * np.sin(a), -1.7 * np.cos(a), np.pi / 2 - a) @ cam.T_base_cam
        m.integrate(depth, cam.K, np.asarray(T))
    enc, wr, dec = [], [], []
    data = b""
    for _ in range(writes):
        t0 = time.perf_counter()
        data = encode(m, {"frames_fused": 24})
        t1 = time.perf_counter()
        write_atomic(work / "map.ckpt", data)
        t2 = time.perf_counter()
        decode(data, cfg)
        t3 = time.perf_counter()
        enc.append(t1 - t0)
        wr.append(t2 - t1)
        dec.append(t3 - t2)
    ms = [1000 * statistics.median(x) for x in (enc, wr, dec)]
    return ms[0], ms[1], ms[2], len(data)


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.array(xs), q)) if xs else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--service", choices=("estimator", "planner", "both", "none"), default="both")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="muackpt") as d:
        e_ms, w_ms, d_ms, n = checkpoint_cost(Path(d))
    print(
        f"checkpoint of the default map (24 views fused): {n / 1024:.0f} KiB, encode {e_ms:.1f} ms, "
        f"write+fsync+rename {w_ms:.1f} ms, decode {d_ms:.1f} ms (medians of 20)",
        flush=True,
    )
    if args.service == "none":
        return 0
    for service in ("estimator", "planner") if args.service == "both" else (args.service,):
        times: list[float] = []
        lost: list[int] = []
        for i in range(args.runs):
            with tempfile.TemporaryDirectory(prefix="muarec") as d:
                if service == "estimator":
                    t, n = estimator_run(Path(d))
                    extra = ""
                else:
                    t, n, c = planner_run(Path(d))
                    saved = max(1, c.get("checkpoint.saved", 0))
                    extra = (
                        f" checkpoint {c.get('checkpoint.ms', 0) / saved:.1f} ms and "
                        f"{c.get('checkpoint.bytes', 0) / saved / 1024:.0f} KiB per write (every 2 frames)"
                    )
            times.append(t)
            lost.append(n)
            print(
                f"{service} run {i + 1}: recovery {t:.2f} s (process up after {READY[-1]:.2f} s), "
                f"lost {n}{extra}",
                flush=True,
            )
        print(
            f"{service}: recovery p50 {statistics.median(times):.2f} s, p90 {_pct(times, 90):.2f} s over "
            f"{len(times)} runs; lost {sum(lost)} in all",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
