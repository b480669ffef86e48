"""System benchmark: plan-query round trips to a real planner process, on loopback and across hosts.

Stages (each measured by a client process against real ``mua-nbv estimator`` and ``mua-nbv planner``
processes, shared memory off, peers with explicit endpoints):

- ``plan(tracking)``: a plan query with the ``tracking`` policy (no scoring): the round trip is
  transport + codecs + two ``belief/at`` queries of the planner to the estimator + candidate generation;
- ``plan(mc)``: the same query with the configured method (``mc``, N = 40): adds clustering and scoring;
- ``frame+plan(tracking)``: publish one 320x240 depth frame (~300 KB) and query a tracking plan, which
  waits until that frame is fused: frame transport + fusion + the plan above.

With ``ip netns`` permitted, the same stages run with estimator, planner and client in three network
namespaces joined by veth pairs on a bridge (``bridge.tools.netns.NetnsLan``), i.e. over a real link.
The client is ``python -m mua_bench.bridge_system client ...`` and prints its samples as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bridge.tools.netns import NetnsLan, netns_unavailable_reason
from bridge.tools.procs import ServiceProcess, bridge_command
from mua_bench.bridge import latency_row

STAGES = ("plan(tracking)", "plan(mc)", "frame+plan(tracking)")


def _frame(t_s: float, seq: int) -> Any:
    """A depth frame of a flat 0.6 m square 1.7 m in front of the camera (what the map fuses is not timed)."""
    from mapping import DepthFrame
    from mapping.camera import Camera
    from mapping.geometry import planar_T

    cam = Camera()
    depth = np.zeros((cam.height, cam.width), dtype=np.float32)
    half = int(0.3 / 1.7 * cam.fx)
    depth[int(cam.cy) - half : int(cam.cy) + half, int(cam.cx) - half : int(cam.cx) + half] = 1.7
    T = planar_T(0.5 * t_s, -1.7, math.pi / 2) @ cam.T_base_cam
    return DepthFrame(t_s=t_s, depth_m=depth, K=cam.K, T_world_cam=T, seq=seq)


def client_main(argv: list[str]) -> int:
    """The measuring client (a separate process, possibly in another namespace); prints JSON samples."""
    p = argparse.ArgumentParser(prog="bench_system client")
    p.add_argument("--connect", action="append", required=True)
    p.add_argument("--prefix", default="mua")
    p.add_argument("--n", type=int, default=50)
    p.add_argument("--warmup", type=int, default=3)
    args = p.parse_args(argv)

    from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
    from bridge.net.session import ZenohSettings, open_session
    from bridge.tools.sim_node import wait_for_services
    from planner import PlanRequest

    settings = ZenohSettings(connect=tuple(args.connect), prefix=args.prefix)
    samples: dict[str, list[float]] = {s: [] for s in STAGES}
    with open_session(settings) as session:
        wait_for_services(session, settings, 30.0)
        est = ZenohEstimatorPort(session, settings.keys, "bench-sys", timeout_s=10.0)
        plan = ZenohPlannerPort(session, settings.keys, "bench-sys", timeout_s=30.0, retries=0)
        for k in range(3):
            est.update(float(k), np.array([0.5 * k, 0.0]))
        t_s = 2.0
        plan.integrate(_frame(t_s, 0))

        def request(i: int, policy: str | None) -> PlanRequest:
            return PlanRequest(
                t_s=t_s,
                dt_s=1.0,
                robot_pose=(1.0, -1.7, math.pi / 2),
                limits=(1.0, math.pi / 2),
                rng_seed=i,
                iteration=i,
                policy=policy,
            )

        for i in range(args.n + args.warmup):
            for stage, policy, with_frame in (
                ("plan(tracking)", "tracking", False),
                ("plan(mc)", None, False),
                ("frame+plan(tracking)", "tracking", True),
            ):
                t0 = time.perf_counter()
                if with_frame:
                    plan.integrate(_frame(t_s, i + 1))
                plan.plan(request(i, policy))
                if i >= args.warmup:
                    samples[stage].append(1e3 * (time.perf_counter() - t0))
        est.close()
        plan.close()
    print(json.dumps(samples))
    return 0


def _measure(n: int, warmup: int, lan: NetnsLan | None, workdir: Path) -> dict[str, list[float]]:
    host = [lan.address(i) for i in range(3)] if lan else ["127.0.0.1"] * 3
    prefix = f"muabench{int(time.time() * 1000) % 10**9}"
    pre = [tuple(lan.exec_prefix(i)) if lan else () for i in range(3)]
    est = ServiceProcess(
        "estimator",
        bridge_command("estimator", "--listen", f"tcp/{host[0]}:0", "--prefix", prefix),
        workdir / "estimator.log",
        prefix=pre[0],
        ready_file=workdir / "estimator.ready",
    )
    pln: ServiceProcess | None = None
    try:
        # Each service binds a free port itself and reports it (the namespaces share this filesystem).
        est.start()
        e_ep = est.wait_ready(30.0)[0]
        pln = ServiceProcess(
            "planner",
            bridge_command("planner", "--listen", f"tcp/{host[1]}:0", "--connect", e_ep, "--prefix", prefix),
            workdir / "planner.log",
            prefix=pre[1],
            ready_file=workdir / "planner.ready",
        )
        pln.start()
        p_ep = pln.wait_ready(30.0)[0]
    except BaseException:
        for proc in (pln, est):
            if proc is not None:
                proc.stop()
        raise
    client = ServiceProcess(
        "client",
        [
            *pre[2],
            sys.executable,
            "-m",
            "mua_bench.bridge_system",
            "client",
            "--connect",
            e_ep,
            "--connect",
            p_ep,
            "--prefix",
            prefix,
            "--n",
            str(n),
            "--warmup",
            str(warmup),
        ],
        workdir / "client.log",
    )
    try:
        client.start()
        rc = client.wait(600)
        if rc != 0:
            raise RuntimeError(f"bench client failed (code {rc}): {client.log_text(2000)}")
    finally:
        for proc in (client, pln, est):
            proc.stop()
    return json.loads(client.log_text().strip().splitlines()[-1])


def run(quick: bool = False) -> dict[str, Any]:
    n, warmup = (3, 1) if quick else (100, 5)
    rows: list[dict[str, Any]] = []
    notes = [
        "client, estimator and planner are three processes; shared memory off; peers, explicit endpoints",
        "plan(mc): default planner (N = 40, 72 candidates) on a map of synthetic frames; the map does not "
        "change between these queries, so the planner reuses its ellipsoid proxy (clustering not timed)",
        "plan(tracking) compute is ~2.5 ms and the 20 KB reply costs ~0.7 ms to encode + ~1.4 ms to decode; "
        "the rest is transport and the planner's two belief/at queries",
    ]
    with tempfile.TemporaryDirectory(prefix="mua-bench-system-") as tmp:
        loop = _measure(n, warmup, None, Path(tmp))
        rows += [latency_row(f"{s} loopback", v, link="loopback") for s, v in loop.items()]
        reason = netns_unavailable_reason()
        if reason is None:
            lan = NetnsLan(3, tag=f"muab{int(time.time()) % 100000}").up()
            try:
                across = _measure(n, warmup, lan, Path(tmp) / "netns")
            finally:
                lan.down()
            rows += [latency_row(f"{s} netns veth", v, link="netns veth+bridge") for s, v in across.items()]
        else:
            notes.append(f"network-namespace rows skipped: {reason}")
    return {"name": "bridge-system", "rows": rows, "notes": notes}


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "client":
        sys.exit(client_main(sys.argv[2:]))
    print(
        "usage: python -m mua_bench.bridge_system client --connect EP ..."
        "  (or: mua-nbv bench bridge-system)"
    )
    sys.exit(2)
