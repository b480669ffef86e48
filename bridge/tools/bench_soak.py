"""Soak: the estimator and planner services under a fixed, realistic load for ``--minutes`` (default 30).

Real ``mua-nbv estimator`` and ``mua-nbv planner`` processes and a load-generator process (``python -m
bridge.tools.bench_soak gen ...``) on loopback, shared memory off. The generator publishes 10 targets at
20 Hz each through the advanced publishers the real sources use and times every fix to the first belief
of its target that includes it (``bench_estimator.cover_latencies``); every ``plan_period`` seconds it
also publishes one 640x480 depth frame and asks the planner for a plan (the robot's own target gets a
fix first, through the estimator port). It prints one JSON line per sample period (a minute): fixes
sent and answered, fix-to-belief p50/p90/p99/max, plans and their latency.

This process samples both services' RSS and CPU time from ``/proc`` at the same period, joins the two
by period and prints a table and a verdict on flatness: the least-squares slope of RSS (MB/min) and of
the per-minute p99 (ms/min) over the periods after the first (warm-up: imports, first plans). Flat means
a fitted rise over the run below ``RSS_RISE_MB`` and below ``P99_RISE`` of the median p99 (or 2 ms).
Bounded: every child is stopped at ``minutes`` plus a short margin, whatever happened.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from bridge.tools.bench_estimator import _proc_stats, belief_recorder, cover_latencies
from bridge.tools.procs import ServiceProcess, bridge_command

TARGETS, RATE_HZ, PLAN_PERIOD_S = 10, 20.0, 5.0
RSS_RISE_MB = 5.0  # fitted RSS rise over the run below this: flat
P99_RISE = 0.25  # fitted p99 rise over the run below this fraction of the median p99 (or 2 ms): flat


def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 3) if values else None


def gen_main(argv: list[str]) -> int:
    """The load generator: fixes at a fixed rate, a plan every ``plan_period`` s, a JSON line per period."""
    p = argparse.ArgumentParser(prog="bench_soak gen")
    p.add_argument("--connect", action="append", required=True)
    p.add_argument("--prefix", required=True)
    p.add_argument("--duration", type=float, required=True)
    p.add_argument("--period", type=float, default=60.0)
    p.add_argument("--plan-period", type=float, default=PLAN_PERIOD_S)
    args = p.parse_args(argv)

    from bridge.clients.position_source import PositionSource
    from bridge.nodes.session import ZenohSettings, open_session
    from bridge.tools.sim_node import wait_for_services
    from bridge.wire import codecs
    from bridge.wire.history import cache_samples

    settings = ZenohSettings(connect=tuple(args.connect), prefix=args.prefix)
    keys = settings.keys
    ids = [f"soak{j}" for j in range(TARGETS)]
    robot = "cam"
    rng = np.random.default_rng(0)
    with open_session(settings) as session:
        wait_for_services(session, settings, 30.0)
        got: dict[str, list[tuple[float, float]]] = {}
        sub = session.declare_subscriber(keys.belief("*"), belief_recorder(got))
        sources = [
            PositionSource(
                session,
                keys.position(i),
                encoding=codecs.POSITION_JSON_ENCODING,
                cache_max_samples=cache_samples(RATE_HZ),
            )
            for i in ids
        ]
        if not all(s.wait_matched(20.0) for s in sources):
            print(json.dumps({"error": "no estimator subscriber"}), flush=True)
            return 1
        planner = _Planner(session, keys, robot, args.plan_period)
        sent: dict[str, list[tuple[float, float]]] = {}
        n_periods = max(1, round(args.duration / args.period))
        t0 = time.monotonic()
        planner.start()

        def report(period: int) -> None:
            """Period ``period`` (0-based), reported one period late: its last beliefs have arrived."""
            lo, hi = t0 + period * args.period, t0 + (period + 1) * args.period
            window = {tid: [f for f in fx if lo <= f[1] < hi] for tid, fx in sent.items()}
            lat = cover_latencies(window, got)
            ok = [v for v in lat if v is not None]
            plan_ms = [ms for ts, ms in list(planner.plans) if lo <= ts < hi]
            row = {
                "period": period + 1,
                "sent": len(lat),
                "answered": len(ok),
                "p50_ms": _pct(ok, 50),
                "p90_ms": _pct(ok, 90),
                "p99_ms": _pct(ok, 99),
                "max_ms": round(max(ok), 3) if ok else None,
                "plans": len(plan_ms),
                "plan_p50_ms": _pct(plan_ms, 50),
                "plan_max_ms": round(max(plan_ms), 3) if plan_ms else None,
                "plan_errors": planner.errors,
            }
            print(json.dumps(row), flush=True)
            for fx in sent.values():  # bounded memory: what the reported period held is forgotten
                fx[:] = [f for f in fx if f[1] >= hi]
            for bl in got.values():  # in place (the callback appends to these lists meanwhile)
                del bl[: sum(1 for b in list(bl) if b[1] < hi - 1.0)]

        k = 0
        for period in range(n_periods):
            end = t0 + (period + 1) * args.period
            while (due := t0 + k / RATE_HZ) < end:
                if (wait := due - time.monotonic()) > 0:
                    time.sleep(wait)
                t_src = k / RATE_HZ
                for j, (tid, src) in enumerate(zip(ids, sources, strict=True)):
                    x, y = 0.5 * t_src + rng.normal(0, 0.05), float(j) + rng.normal(0, 0.05)
                    msg = codecs.PositionMsg(t=t_src, x=float(x), y=float(y), seq=k)
                    sent.setdefault(tid, []).append((t_src, time.monotonic()))
                    src.put(codecs.encode_position(msg))
                k += 1
            if period > 0:
                report(period - 1)
        time.sleep(1.0)  # the last fixes' beliefs arrive
        report(n_periods - 1)
        planner.stop()
        for s in sources:
            s.close()
        sub.undeclare()
    return 0


class _Planner:
    """A thread: every ``period_s`` a fix for the robot's target, a 640x480 frame, then a timed plan."""

    def __init__(self, session: Any, keys: Any, robot: str, period_s: float) -> None:
        from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort

        self.est = ZenohEstimatorPort(session, keys, robot, timeout_s=10.0)
        self.plan = ZenohPlannerPort(session, keys, robot, timeout_s=30.0, retries=0)
        self.depth = session.declare_publisher(keys.depth(robot))
        self.period_s = period_s
        self.plans: list[tuple[float, float]] = []  # (start time, plan ms)
        self.errors = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        from bridge.tools.bench_ingest import _vga_frame
        from bridge.wire import codecs
        from planner import PlanRequest

        n = 0
        while not self._stop.wait(0.0 if n == 0 else self.period_s):
            t_plan = float(n) * self.period_s
            try:
                self.est.update(t_plan, np.array([0.1 * n, 0.0]))
                self.depth.put(codecs.encode_depth(_vga_frame(t_plan, n)))
                req = PlanRequest(
                    t_s=t_plan,
                    dt_s=1.0,
                    robot_pose=(1.0, -1.7, math.pi / 2),
                    limits=(1.0, math.pi / 2),
                    rng_seed=n,
                )
                self._stop.wait(0.1)  # the frame is fused (or queued) before the plan is asked
                t_q = time.perf_counter()
                self.plan.plan(req)
                self.plans.append((time.monotonic(), 1e3 * (time.perf_counter() - t_q)))  # by completion
            except Exception as exc:  # a failed plan is counted and shown; the soak goes on
                self.errors += 1
                print(json.dumps({"plan_error": f"{type(exc).__name__}: {exc}"[:200]}), flush=True)
            n += 1

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(40.0)
        self.depth.undeclare()
        self.est.close()
        self.plan.close()


def slope_per_min(minutes: list[float], values: list[float]) -> float:
    """Least-squares slope of ``values`` against ``minutes`` (per minute); 0 with fewer than 2 points."""
    if len(values) < 2:
        return 0.0
    return float(np.polyfit(np.asarray(minutes, float), np.asarray(values, float), 1)[0])


def verdict(rows: list[dict[str, Any]], period_s: float) -> dict[str, Any]:
    """Slopes and the flatness verdict over the rows after the first (the warm-up period)."""
    steady = rows[1:] if len(rows) > 2 else rows
    mins = [r["period"] * period_s / 60.0 for r in steady]
    span = (mins[-1] - mins[0]) if len(mins) > 1 else 0.0
    rss = slope_per_min(mins, [r["estimator_rss_mb"] for r in steady])
    prss = slope_per_min(mins, [r["planner_rss_mb"] for r in steady])
    p99s = [r["p99_ms"] for r in steady if r.get("p99_ms") is not None]
    p99 = slope_per_min([m for m, r in zip(mins, steady, strict=True) if r.get("p99_ms") is not None], p99s)
    med = float(np.median(p99s)) if p99s else math.nan
    p99_limit = max(2.0, P99_RISE * med) if p99s else math.inf
    flat = {
        "estimator_rss": abs(rss * span) < RSS_RISE_MB,
        "planner_rss": abs(prss * span) < RSS_RISE_MB,
        "p99": p99 * span < p99_limit,
    }
    return {
        "estimator_rss_slope_mb_per_min": round(rss, 4),
        "planner_rss_slope_mb_per_min": round(prss, 4),
        "p99_slope_ms_per_min": round(p99, 4),
        "median_p99_ms": round(med, 3),
        "fitted_rise_over_run": {
            "estimator_rss_mb": round(rss * span, 2),
            "planner_rss_mb": round(prss * span, 2),
            "p99_ms": round(p99 * span, 2),
        },
        "flat": flat,
        "verdict": "flat"
        if all(flat.values())
        else "not flat: " + ", ".join(k for k, v in flat.items() if not v),
        # a rise that levels off (a cache filling) vs one that goes on (a leak): the last half alone
        "second_half_slope_per_min": _half_slopes(steady, period_s),
    }


def _half_slopes(rows: list[dict[str, Any]], period_s: float) -> dict[str, float]:
    half = rows[len(rows) // 2 :]
    mins = [r["period"] * period_s / 60.0 for r in half]
    with_p99 = [r for r in half if r.get("p99_ms") is not None]
    return {
        "estimator_rss_mb": round(slope_per_min(mins, [r["estimator_rss_mb"] for r in half]), 4),
        "planner_rss_mb": round(slope_per_min(mins, [r["planner_rss_mb"] for r in half]), 4),
        "p99_ms": round(
            slope_per_min([r["period"] * period_s / 60.0 for r in with_p99], [r["p99_ms"] for r in with_p99]),
            4,
        ),
    }


def run(quick: bool = False, minutes: float | None = None) -> dict[str, Any]:
    """``minutes`` of soak (default 30; ``quick``: 20 s in 5 s periods, a smoke run)."""
    if quick:
        duration, period = 20.0, 5.0
    else:
        duration, period = 60.0 * (30.0 if minutes is None else float(minutes)), 60.0
    prefix = f"muasoak{int(time.time() * 1000) % 10**8}"
    rows: list[dict[str, Any]] = []
    loads: list[float] = []
    with tempfile.TemporaryDirectory(prefix="mua-bench-soak-") as tmp:
        work = Path(tmp)
        est = ServiceProcess(
            "estimator",
            bridge_command(
                "estimator", "--listen", "tcp/127.0.0.1:0", "--prefix", prefix, "--node-id", "soak"
            ),
            work / "estimator.log",
            ready_file=work / "e.ready",
        )
        procs: list[ServiceProcess] = [est]
        try:
            est.start()
            e_ep = est.wait_ready(30.0)[0]
            pln = ServiceProcess(
                "planner",
                bridge_command(
                    "planner",
                    "--listen",
                    "tcp/127.0.0.1:0",
                    "--connect",
                    e_ep,
                    "--prefix",
                    prefix,
                    "--node-id",
                    "p0",
                ),
                work / "planner.log",
                ready_file=work / "p.ready",
            )
            procs.append(pln)
            pln.start()
            p_ep = pln.wait_ready(30.0)[0]
            gen = ServiceProcess(
                "gen",
                [
                    sys.executable,
                    "-m",
                    "bridge.tools.bench_soak",
                    "gen",
                    "--connect",
                    e_ep,
                    "--connect",
                    p_ep,
                    "--prefix",
                    prefix,
                    "--duration",
                    str(duration),
                    "--period",
                    str(period),
                ],
                work / "gen.log",
            )
            procs.append(gen)
            gen.start()
            samples: list[tuple[float, float, float, float]] = []  # est cpu, est rss, planner cpu, rss
            t0 = time.monotonic()
            prev = (_proc_stats(est.pid)[0], 0.0, _proc_stats(pln.pid)[0], 0.0)  # type: ignore[arg-type]
            for i in range(1, round(duration / period) + 1):
                while (left := t0 + i * period + 0.5 - time.monotonic()) > 0 and gen.running():
                    time.sleep(min(left, 1.0))
                if not (est.running() and pln.running()):
                    raise RuntimeError(
                        f"a service died during the soak: {est.log_text(1500)}{pln.log_text(1500)}"
                    )
                e_cpu, e_rss, _ = _proc_stats(est.pid)  # type: ignore[arg-type]
                p_cpu, p_rss, _ = _proc_stats(pln.pid)  # type: ignore[arg-type]
                samples.append((e_cpu, e_rss, p_cpu, p_rss))
                loads.append(os.getloadavg()[0])
            rc = gen.wait(period + 30.0)
            lines = [json.loads(ln) for ln in gen.log_text().splitlines() if ln.startswith("{")]
            if rc != 0:
                raise RuntimeError(f"load generator failed (code {rc}): {gen.log_text(2000)}")
        finally:
            for proc in reversed(procs):
                proc.stop()
    per = [ln for ln in lines if "period" in ln]
    plan_errors = [ln["plan_error"] for ln in lines if "plan_error" in ln]
    for ln, smp, load in zip(per, samples, loads, strict=False):
        cpu_e = 100.0 * (smp[0] - prev[0]) / period
        cpu_p = 100.0 * (smp[2] - prev[2]) / period
        prev = smp
        rows.append(
            {
                "stage": f"{'period' if quick else 'minute'} {ln['period']}",
                **{k: v for k, v in ln.items() if k != "plan_errors"},
                "lost": ln["sent"] - ln["answered"],
                "estimator_rss_mb": round(smp[1], 1),
                "estimator_cpu_pct": round(cpu_e, 1),
                "planner_rss_mb": round(smp[3], 1),
                "planner_cpu_pct": round(cpu_p, 1),
                "load1": round(load, 2),
            }
        )
    v = verdict(rows, period) if rows else {"verdict": "no data"}
    notes = [
        f"{TARGETS} targets x {RATE_HZ:g} Hz into a real estimator process, a plan (after a new 640x480 "
        f"frame) every {PLAN_PERIOD_S:g} s from a real planner process; loopback, shared memory off",
        "fix-to-belief: from the generator's put to the first belief of its target including the fix",
        f"verdict ({v['verdict']}): slopes over the periods after the first; flat = fitted rise over the run "
        f"< {RSS_RISE_MB:g} MB RSS and < max(2 ms, {P99_RISE:g} x median p99); slopes of the last half: "
        f"{v.get('second_half_slope_per_min')}",
        f"plan errors: {len(plan_errors)}" + (f" (first: {plan_errors[0]})" if plan_errors else ""),
    ]
    return {"name": "soak", "rows": rows, "verdict": v, "notes": notes, "minutes": duration / 60.0}


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "gen":
        sys.exit(gen_main(sys.argv[2:]))
    print("usage: python -m bridge.tools.bench_soak gen ... (or: mua-nbv bench soak --minutes N)")
    sys.exit(2)
