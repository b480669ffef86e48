"""Scale-out by target: one estimator process against two of one share group (``--share``), same load.

The load generator of ``mua_bench.estimator_load`` (real advanced publishers, one per target) offers
``targets x rate`` fixes/s to one estimator, then to two estimators of one share group that split the
targets by the hash rule (``bridge.nodes.estimator_share``). Throughput is what the estimators fused
(the sum of their ``accepted`` counters over the generator's wall time); at an offered rate above one
process's saturation it is the capacity. Every process shares the machine (2 cores here) with the
generator, so the generator's own load is part of every number. A last row kills one of the two
members (SIGKILL) mid-run and reports the seconds until the survivor published a belief for each of the
dead member's targets (the handover, replayed caches included).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from bridge.tools.procs import ServiceProcess, bridge_command
from mua_bench.bridge import latency_row
from mua_bench.estimator_load import _proc_stats, _status

TARGETS = 20


def _members(workdir: Path, prefix: str, n: int) -> list[ServiceProcess]:
    procs: list[ServiceProcess] = []
    for i in range(n):
        share = ("--share", "bench") if n > 1 else ()
        connect = ("--connect", procs[0].endpoints[0]) if procs else ()
        p = ServiceProcess(
            f"estimator{i}",
            bridge_command(
                "estimator", "--listen", "tcp/127.0.0.1:0", "--node-id", f"b{i}", "--prefix", prefix,
                "--status-period", "0.5", "--peer-wait", "0", *share, *connect,
            ),
            workdir / f"estimator{n}-{i}.log",
            ready_file=workdir / f"estimator{n}-{i}.ready",
        ).start()
        p.wait_ready(30.0)
        procs.append(p)
    return procs


def _settled(procs: list[ServiceProcess], prefix: str) -> None:
    """Wait (bounded) until every member lists all members in its status."""
    want = sorted(f"b{i}" for i in range(len(procs)))
    deadline = time.monotonic() + 20.0
    while len(procs) > 1 and time.monotonic() < deadline:
        views = [(_status(p.endpoints[0], prefix, f"b{i}").get("share") or {}) for i, p in enumerate(procs)]
        if all(v.get("members") == want for v in views):
            return
        time.sleep(0.2)


def _one(
    workdir: Path, n: int, rate: float, duration: float, kill_at_s: float | None = None
) -> dict[str, Any]:
    prefix = f"muabs{int(time.time() * 1000) % 10**8}"
    procs = _members(workdir, prefix, n)
    load1 = os.getloadavg()[0]
    gen = None
    try:
        _settled(procs, prefix)
        cpu0 = [_proc_stats(p.pid)[0] for p in procs]  # type: ignore[arg-type]
        connect = [a for p in procs for a in ("--connect", p.endpoints[0])]
        gen = ServiceProcess(
            "gen",
            [
                sys.executable, "-m", "mua_bench.estimator_load", "gen", *connect, "--prefix", prefix,
                "--targets", str(TARGETS), "--rate", str(rate), "--duration", str(duration),
            ],
            workdir / f"gen-{n}-{rate:g}.log",
        ).start()
        if kill_at_s is not None:
            victim_pid = int(procs[-1].pid or 0)
            threading.Timer(kill_at_s, os.kill, (victim_pid, signal.SIGKILL)).start()
        rc = gen.wait(duration + 90.0)
        alive = [p for p in procs if p.running()]
        cpu1 = [_proc_stats(p.pid)[0] for p in alive]  # type: ignore[arg-type]
        statuses = [_status(p.endpoints[0], prefix, f"b{procs.index(p)}") for p in alive]
        if rc != 0:
            raise RuntimeError(f"load generator failed (code {rc}): {gen.log_text(2000)}")
        out = json.loads(gen.log_text().strip().splitlines()[-1])
    finally:
        if gen is not None:
            gen.stop()
        for p in procs:
            p.stop()
    accepted = sum(int(s.get("counters", {}).get("accepted", 0)) for s in statuses)
    wall = max(out["wall_s"], 1e-9)
    cpu = [round(100.0 * (b - a) / wall, 1) for a, b in zip(cpu0, cpu1, strict=False)]
    label = f"{n} estimator process{'es' if n > 1 else ''}"
    label += ", one killed half-way" if kill_at_s is not None else ""
    return latency_row(
        f"{label}: {TARGETS} targets x {rate:g} Hz ({TARGETS * rate:g} fixes/s offered, {duration:g} s)",
        out["latency_ms"] or [float("nan")],
        sent=out["sent"],
        fused_per_s=round(accepted / wall, 1),
        accepted=accepted,
        dropped_oldest=sum(int(s.get("counters", {}).get("dropped_oldest", 0)) for s in statuses),
        taken_over=sum(int(s.get("counters", {}).get("targets_taken_over", 0)) for s in statuses),
        max_belief_gap_s=round(float(out.get("max_belief_gap_s", 0.0)), 3),
        cpu_pct=cpu,
        load1=round(load1, 2),
    )


def run(quick: bool = False) -> dict[str, Any]:
    duration = 8.0 if quick else 20.0
    rate = 150.0  # 3,000 fixes/s offered: above one process's saturation on this machine
    with tempfile.TemporaryDirectory(prefix="mua-bench-share-") as tmp:
        rows = [_one(Path(tmp), 1, rate, duration), _one(Path(tmp), 2, rate, duration)]
        rows.append(_one(Path(tmp), 2, 20.0, duration, kill_at_s=duration / 2))
    ratio = rows[1]["fused_per_s"] / max(rows[0]["fused_per_s"], 1e-9)
    notes = [
        f"2 processes fused {ratio:.2f}x the fixes of 1 at the same offered rate (target >= 1.8x)",
        "fix-to-belief latency as in estimator-load (first belief including the fix); each member still "
        "receives every fix and drops the ones of the targets it does not own",
        "the last row kills one member half-way; its lost fixes are those of the dead member's targets "
        "replayed from the sources' caches by the survivor (none lost when the caches cover the run)",
    ]
    return {"name": "estimator-share", "rows": rows, "notes": notes}
