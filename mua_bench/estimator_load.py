"""Estimator service under load: many targets at a high fix rate, and the overload point.

A real ``mua-nbv estimator`` process and a load-generator process (``python -m
mua_bench.estimator_load gen ...``) on loopback, shared memory off. The generator publishes ``targets``
tracks at ``rate`` Hz each through the advanced publishers the real sources use, subscribes to the
beliefs, and times each fix from its put to the belief carrying its time (one clock: the generator's).
The estimator's CPU time and RSS come from ``/proc``; its own counters say what it dropped or missed.
Under a backlog the service publishes one belief for several queued fixes of a target (it coalesces), so
a fix counts as answered by the first belief of its target that includes it (``current.t`` at or past
the fix's time: the generator's fixes arrive in order). ``lost`` are the fixes the service did not fuse
(its ``accepted`` counter against the fixes sent: dropped under overload, counted ``dropped_oldest``);
a dropped fix's latency is the time until a belief past it arrived.

Rows: ``10 targets x 100 Hz`` for 60 s (``--quick``: 10 s), then a ramp of rates (10 s each) for the
overload point: the first total rate whose p99 fix-to-belief latency passes 100 ms. The generator shares the
machine (2 cores here) with the service, so its own load is part of every number.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bridge.tools.procs import ServiceProcess, bridge_command
from mua_bench.bridge import latency_row

OVERLOAD_MS = 100.0
RAMP_HZ = (20.0, 40.0, 60.0, 80.0, 100.0, 150.0, 200.0, 300.0)  # per target, 10 targets


def gen_main(argv: list[str]) -> int:
    """The load generator: publish, collect beliefs, print one JSON line of results."""
    p = argparse.ArgumentParser(prog="bench_estimator gen")
    p.add_argument("--connect", required=True, action="append", help="an endpoint (repeatable)")
    p.add_argument("--prefix", required=True)
    p.add_argument("--targets", type=int, default=10)
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--duration", type=float, default=60.0)
    args = p.parse_args(argv)

    from bridge.clients.position_source import PositionSource
    from bridge.net.history import cache_samples
    from bridge.net.session import ZenohSettings, open_session
    from bridge.wire import codecs

    settings = ZenohSettings(connect=tuple(args.connect), prefix=args.prefix)
    keys = settings.keys
    sent: dict[str, list[tuple[float, float]]] = {}
    got: dict[str, list[tuple[float, float]]] = {}
    on_belief = belief_recorder(got)

    with open_session(settings) as session:
        sub = session.declare_subscriber(keys.belief("*"), on_belief)
        ids = [f"load{j}" for j in range(args.targets)]
        sources = [
            PositionSource(
                session,
                keys.position(i),
                encoding=codecs.POSITION_JSON_ENCODING,
                cache_max_samples=cache_samples(args.rate),
            )
            for i in ids
        ]
        if not all(s.wait_matched(20.0) for s in sources):
            print(json.dumps({"error": "no estimator subscriber"}))
            return 1
        n = int(args.duration * args.rate)
        rng = np.random.default_rng(0)
        t0 = time.monotonic()
        for k in range(n):
            due = t0 + k / args.rate
            if (wait := due - time.monotonic()) > 0:
                time.sleep(wait)
            t_src = k / args.rate
            for j, (tid, src) in enumerate(zip(ids, sources, strict=True)):
                x, y = 0.5 * t_src + rng.normal(0, 0.05), float(j) + rng.normal(0, 0.05)
                payload = codecs.encode_position(codecs.PositionMsg(t=t_src, x=float(x), y=float(y), seq=k))
                sent.setdefault(tid, []).append((t_src, time.monotonic()))
                src.put(payload)
        wall = time.monotonic() - t0
        last_t = (n - 1) / args.rate
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(
            not got.get(tid) or got[tid][-1][0] < last_t for tid in ids
        ):
            time.sleep(0.05)
        time.sleep(0.2)
        for s in sources:
            s.close()
        sub.undeclare()
    lat = [ms for ms in cover_latencies(sent, got) if ms is not None]
    n_sent = sum(len(v) for v in sent.values())
    n_beliefs = sum(len(v) for v in got.values())
    # the longest silence of a target's belief stream while it was fed (a handover shows here)
    gaps = [b[1] - a[1] for v in got.values() for a, b in itertools.pairwise(v)]
    doc = {"sent": n_sent, "covered": len(lat), "beliefs": n_beliefs, "wall_s": wall, "latency_ms": lat}
    print(json.dumps({**doc, "max_belief_gap_s": max(gaps, default=0.0)}))
    return 0


def belief_recorder(got: dict[str, list[tuple[float, float]]]) -> Any:
    """A subscriber callback appending ``(current.t, receipt time)`` per target to ``got``."""

    def on_belief(sample: Any) -> None:
        now = time.monotonic()
        try:
            doc = json.loads(sample.payload.to_bytes())
            got.setdefault(str(doc["target_id"]), []).append((float(doc["current"]["t"]), now))
        except (ValueError, KeyError, TypeError):
            pass

    return on_belief


def cover_latencies(
    sent: dict[str, list[tuple[float, float]]], got: dict[str, list[tuple[float, float]]]
) -> list[float | None]:
    """Per fix (targets in order, fixes in send order): ms from its put to the first belief of its target
    received after it whose ``current.t`` is at or past the fix's time; None when no belief included it."""
    out: list[float | None] = []
    for tid, fixes in sent.items():
        beliefs = got.get(tid, [])
        j = 0
        for t_fix, t_put in fixes:
            while j < len(beliefs) and (beliefs[j][0] < t_fix or beliefs[j][1] < t_put):
                j += 1
            out.append(1000.0 * (beliefs[j][1] - t_put) if j < len(beliefs) else None)
    return out


def _proc_stats(pid: int) -> tuple[float, float, float]:
    """(CPU seconds user+system, RSS MB, peak RSS MB) of a process."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    cpu = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    status = Path(f"/proc/{pid}/status").read_text()
    kb = {line.split(":")[0]: float(line.split()[1]) for line in status.splitlines() if line.startswith("Vm")}
    return cpu, kb.get("VmRSS", 0.0) / 1024.0, kb.get("VmHWM", 0.0) / 1024.0


def _status(endpoint: str, prefix: str, node_id: str = "bench") -> dict[str, Any]:
    from bridge.net.session import ZenohSettings, open_session

    settings = ZenohSettings(connect=(endpoint,), prefix=prefix)
    with open_session(settings) as session:
        sub = session.declare_subscriber(settings.keys.status("estimator", node_id), lambda s: box.append(s))
        box: list[Any] = []
        deadline = time.monotonic() + 5.0
        while not box and time.monotonic() < deadline:
            time.sleep(0.05)
        sub.undeclare()
    return json.loads(box[0].payload.to_bytes()) if box else {}


def _one(workdir: Path, targets: int, rate: float, duration: float) -> dict[str, Any]:
    prefix = f"muabe{int(time.time() * 1000) % 10**8}"
    est = ServiceProcess(
        "estimator",
        bridge_command(
            "estimator",
            "--listen",
            "tcp/127.0.0.1:0",
            "--node-id",
            "bench",
            "--prefix",
            prefix,
            "--status-period",
            "0.5",
        ),
        workdir / f"estimator-{targets}x{rate:g}.log",
        ready_file=workdir / f"estimator-{targets}x{rate:g}.ready",
    )
    est.start()
    gen = None
    load1 = os.getloadavg()[0]  # the machine is shared: what else ran matters
    try:
        endpoint = est.wait_ready(30.0)[0]
        cpu0, _, _ = _proc_stats(est.pid)  # type: ignore[arg-type]
        gen = ServiceProcess(
            "gen",
            [
                sys.executable,
                "-m",
                "mua_bench.estimator_load",
                "gen",
                "--connect",
                endpoint,
                "--prefix",
                prefix,
                "--targets",
                str(targets),
                "--rate",
                str(rate),
                "--duration",
                str(duration),
            ],
            workdir / f"gen-{targets}x{rate:g}.log",
        ).start()
        rc = gen.wait(duration + 90.0)
        cpu1, rss, peak = _proc_stats(est.pid)  # type: ignore[arg-type]
        status = _status(endpoint, prefix)
        if rc != 0:
            raise RuntimeError(f"load generator failed (code {rc}): {gen.log_text(2000)}")
        out = json.loads(gen.log_text().strip().splitlines()[-1])
    finally:
        if gen is not None:
            gen.stop()
        est.stop()
    counters = status.get("counters", {})
    lat = out["latency_ms"] or [math.nan]
    extra = {"p90_ms": round(float(np.percentile(lat, 90)), 3), "load1": round(load1, 2)}
    return latency_row(
        f"{targets} targets x {rate:g} Hz ({targets * rate:g} fixes/s, {duration:g} s)",
        lat,
        sent=out["sent"],
        lost=out["sent"] - int(counters.get("accepted", 0)),  # not fused: dropped (overload) or refused
        unanswered=out["sent"] - out["covered"],  # no belief at or past its time ever arrived
        accepted=int(counters.get("accepted", 0)),
        coalesced=int(counters.get("coalesced", 0)),
        cpu_pct=round(100.0 * (cpu1 - cpu0) / max(out["wall_s"], 1e-9), 1),
        rss_mb=round(rss, 1),
        peak_rss_mb=round(peak, 1),
        dropped_oldest=int(counters.get("dropped_oldest", 0)),
        missed=int(counters.get("missed", 0)),
        rejected=int(counters.get("rejected", 0)),
        beliefs_per_s=round(out["beliefs"] / max(out["wall_s"], 1e-9), 1),
        fixes_per_s=round(out["covered"] / max(out["wall_s"], 1e-9), 1),
        **extra,
    )


def run(quick: bool = False) -> dict[str, Any]:
    duration, ramp_s = (10.0, 4.0) if quick else (60.0, 10.0)
    rows: list[dict[str, Any]] = []
    notes = [
        "fix-to-belief latency: from the generator's put to its receipt of the first belief including that "
        "fix (a backlog is coalesced: one belief for several queued fixes of a target)",
        "generator and estimator are two processes sharing the machine; shared memory off; loopback TCP",
        f"overload point: the first total rate of the ramp whose p99 passes {OVERLOAD_MS:g} ms",
    ]
    with tempfile.TemporaryDirectory(prefix="mua-bench-estimator-") as tmp:
        rows.append(_one(Path(tmp), 10, 100.0, duration))
        overload = saturated = None
        for rate in RAMP_HZ:
            row = _one(Path(tmp), 10, rate, ramp_s)
            rows.append(row)
            if overload is None and row["p99_ms"] > OVERLOAD_MS:
                overload = 10 * rate
            if saturated is None and row["dropped_oldest"] > 0:
                saturated = 10 * rate
            if saturated is not None and rate >= 2 * saturated / 10:
                break
    notes.append(
        f"overload point: p99 passed {OVERLOAD_MS:g} ms at {overload:g} fixes/s"
        if overload is not None
        else f"overload point: not reached up to {10 * RAMP_HZ[-1]:g} fixes/s"
    )
    if saturated is not None:
        notes.append(f"saturation: the queue first dropped its oldest fixes at {saturated:g} fixes/s")
    return {"name": "estimator-load", "rows": rows, "notes": notes}


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "gen":
        sys.exit(gen_main(sys.argv[2:]))
    print("usage: python -m mua_bench.estimator_load gen ... (or: mua-nbv bench estimator-load)")
    sys.exit(2)
