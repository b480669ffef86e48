"""Soak: the estimator and planner services under a fixed, realistic load for ``--minutes`` (default 30).

Real ``mua-nbv estimator`` and ``mua-nbv planner`` processes and a load-generator process (``python -m
mua_bench.soak gen ...``, ``mua_bench.soak_gen``) on loopback, shared memory off. The generator
publishes 10 targets at 20 Hz each through the advanced publishers the real sources use and times every
fix to the first belief of its target that includes it (``estimator_load.cover_latencies``); every
``plan_period`` seconds it also publishes one 640x480 depth frame and asks the planner for a plan (the
robot's own target gets a fix first, through the estimator port). It prints one JSON line per sample
period (a minute): fixes sent and answered, fix-to-belief p50/p90/p99/max, plans and their latency,
and running totals of fixes published and fused, frames sent and fused, plan errors.

This process samples both services' RSS and CPU time from ``/proc`` at the same period, joins the two
by period and prints a table and a verdict on flatness: the least-squares slope of RSS (MB/min) and of
the per-minute p99 (ms/min) over the periods after the first (warm-up: imports, first plans). Flat means
a fitted rise over the run below ``RSS_RISE_MB`` and below ``P99_RISE`` of the median p99 (or 2 ms).
Bounded: every child is stopped at ``minutes`` plus a short margin, whatever happened.

``kill_every`` (``--kill-every MIN``): both services run with ``--state-dir`` and are killed with -9
and restarted on the same endpoints every that many minutes; lost = fixes published minus fused and
frames sent minus fused once the run has settled, plus the plans that errored. ``out`` (``--out``):
``progress.jsonl`` there gets one line per period and per kill as they happen (a partial run is
readable), and the services' logs and state folders are kept there.
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import IO, Any

import numpy as np

from bridge.net.history import cache_samples
from bridge.tools.procs import ServiceProcess, bridge_command
from mua_bench.estimator_load import _proc_stats
from mua_bench.soak_gen import PLAN_PERIOD_S, RATE_HZ, SETTLE_S, TARGETS

RSS_RISE_MB = 5.0  # fitted RSS rise over the run below this: flat
P99_RISE = 0.25  # fitted p99 rise over the run below this fraction of the median p99 (or 2 ms): flat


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


class _Stack:
    """The estimator and the planner; after the first start each is restarted on the endpoint it bound
    then, so the peers that dial it (the planner, the generator) find it again."""

    def __init__(self, work: Path, prefix: str, durable: bool) -> None:
        self.work, self.prefix = work, prefix
        self.state = (work / "state") if durable else None
        self.e_ep = self.p_ep = "tcp/127.0.0.1:0"
        self.est: ServiceProcess | None = None
        self.pln: ServiceProcess | None = None
        self.starts = 0

    def _service(self, name: str, listen: str, *args: str) -> ServiceProcess:
        state = () if self.state is None else ("--state-dir", str(self.state / name))
        argv = bridge_command(name, "--listen", listen, "--prefix", self.prefix, *args, *state)
        self.starts += 1
        proc = ServiceProcess(
            name, argv, self.work / f"{name}.log", ready_file=self.work / f"{name}.{self.starts}.ready"
        )
        return proc.start()

    def start(self) -> tuple[float, float]:
        """Start both (the estimator first: the planner dials it); seconds until each was ready."""
        t0 = time.monotonic()
        # With restarts, the queue takes every source's whole cache at once (the recovery backlog).
        queue = () if self.state is None else ("--queue-size", str(2 * TARGETS * cache_samples(RATE_HZ)))
        self.est = self._service("estimator", self.e_ep, "--node-id", "soak", *queue)
        self.e_ep = self.est.wait_ready(60.0)[0]
        t1 = time.monotonic()
        self.pln = self._service("planner", self.p_ep, "--connect", self.e_ep, "--node-id", "p0")
        self.p_ep = self.pln.wait_ready(60.0)[0]
        return t1 - t0, time.monotonic() - t1

    def kill_and_restart(self) -> dict[str, float]:
        """kill -9 both, restart both at once; seconds until each was ready again."""
        assert self.est is not None and self.pln is not None
        smp = self.sample()
        rss = {"estimator_rss_mb": smp[2], "planner_rss_mb": smp[5]}
        self.est.kill9()
        self.pln.kill9()
        up_e, up_p = self.start()
        return {
            "estimator_up_s": round(up_e, 2),
            "planner_up_s": round(up_e + up_p, 2),
            **{k: round(v, 1) for k, v in rss.items()},
        }

    def running(self) -> bool:
        return all(p is not None and p.running() for p in (self.est, self.pln))

    def sample(self) -> tuple[int, float, float, int, float, float]:
        """(estimator pid, CPU s, RSS MB, planner pid, CPU s, RSS MB)."""
        assert self.est is not None and self.pln is not None
        e_cpu, e_rss, _ = _proc_stats(self.est.pid)  # type: ignore[arg-type]
        p_cpu, p_rss, _ = _proc_stats(self.pln.pid)  # type: ignore[arg-type]
        return self.est.pid, e_cpu, e_rss, self.pln.pid, p_cpu, p_rss  # type: ignore[return-value]

    def logs(self, chars: int) -> str:
        return "".join(p.log_text(chars) for p in (self.est, self.pln) if p is not None)

    def stop(self) -> None:
        for p in (self.pln, self.est):
            if p is not None:
                p.stop()


def _row(
    ln: dict[str, Any], smp: tuple, prev: tuple | None, load: float, period: float, quick: bool
) -> dict[str, Any]:
    """One table row: the generator's line for a period joined with this process's sample of it."""

    def cpu(i_pid: int, i_cpu: int) -> float:
        # A restarted service starts its CPU time from zero.
        before = prev[i_cpu] if prev is not None and prev[i_pid] == smp[i_pid] else 0.0
        return round(100.0 * (smp[i_cpu] - before) / period, 1)

    return {
        "stage": f"{'period' if quick else 'minute'} {ln['period']}",
        **{k: v for k, v in ln.items() if k not in ("plan_errors", "totals")},
        "lost": ln["sent"] - ln["answered"],
        "estimator_rss_mb": round(smp[2], 1),
        "estimator_cpu_pct": cpu(0, 1),
        "planner_rss_mb": round(smp[5], 1),
        "planner_cpu_pct": cpu(3, 4),
        "load1": round(load, 2),
    }


def _gen_lines(gen: ServiceProcess) -> list[dict[str, Any]]:
    out = []
    for ln in gen.log_text().splitlines():
        if ln.startswith("{"):
            try:
                out.append(json.loads(ln))
            except ValueError:
                pass
    return out


class _Progress:
    """``progress.jsonl``: one line per period (the generator's line joined with the sample) and per kill,
    appended and flushed as they happen."""

    def __init__(self, out: Path | None, quick: bool, period: float) -> None:
        self.fh: IO[str] | None = None
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            self.fh = open(out / "progress.jsonl", "a", encoding="utf-8")  # closed in close()
        self.quick, self.period = quick, period
        self.rows: list[dict[str, Any]] = []

    def write(self, doc: dict[str, Any]) -> None:
        if self.fh is not None:
            self.fh.write(json.dumps(doc) + "\n")
            self.fh.flush()

    def catch_up(self, lines: list[dict[str, Any]], samples: list[tuple], loads: list[float]) -> None:
        """Rows for the periods both the generator and the sampler have reported, not written yet."""
        per = [ln for ln in lines if "period" in ln]
        for ln in per[len(self.rows) : min(len(per), len(samples))]:
            i = len(self.rows)
            row = _row(ln, samples[i], samples[i - 1] if i else None, loads[i], self.period, self.quick)
            self.rows.append(row)
            self.write({**row, "totals": ln.get("totals", {})})

    def close(self) -> None:
        if self.fh is not None:
            self.fh.close()


def run(
    quick: bool = False,
    minutes: float | None = None,
    kill_every: float | None = None,
    out: Path | None = None,
) -> dict[str, Any]:
    """``minutes`` of soak (default 30; ``quick``: 20 s in 5 s periods, a smoke run); ``kill_every``
    minutes, both services killed with -9 and restarted on their state folders; progress in ``out``."""
    if quick:
        duration, period = 20.0, 5.0
    else:
        duration, period = 60.0 * (30.0 if minutes is None else float(minutes)), 60.0
    prefix = f"muasoak{int(time.time() * 1000) % 10**8}"
    progress = _Progress(out, quick, period)
    kills: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="mua-bench-soak-") as tmp:
        work = Path(tmp) if out is None else out / "work"
        work.mkdir(parents=True, exist_ok=True)
        stack = _Stack(work, prefix, durable=kill_every is not None)
        gen = None
        try:
            stack.start()
            gen = ServiceProcess(
                "gen",
                [
                    sys.executable,
                    "-m",
                    "mua_bench.soak",
                    "gen",
                    "--connect",
                    stack.e_ep,
                    "--connect",
                    stack.p_ep,
                    "--prefix",
                    prefix,
                    "--duration",
                    str(duration),
                    "--period",
                    str(period),
                ],
                work / "gen.log",
            )
            gen.start()
            lines = _sample(stack, gen, progress, kills, duration, period, kill_every)
        finally:
            if gen is not None:
                gen.stop()
            stack.stop()
            progress.close()
    return _result(progress.rows, lines, kills, duration, period, kill_every)


def _sample(
    stack: _Stack,
    gen: ServiceProcess,
    progress: _Progress,
    kills: list[dict[str, Any]],
    duration: float,
    period: float,
    kill_every: float | None,
) -> list[dict[str, Any]]:
    """Sample the services every period (killing and restarting them when due) until the generator ends."""
    samples: list[tuple] = []
    loads: list[float] = []
    t0 = time.monotonic()
    next_kill = t0 + 60.0 * kill_every if kill_every else math.inf
    last_kill = t0 + duration - max(period, 60.0)  # none in the last minute: the run settles on live services
    for i in range(1, round(duration / period) + 1):
        while (left := t0 + i * period + 0.5 - time.monotonic()) > 0 and gen.running():
            if next_kill <= min(last_kill, time.monotonic()):
                minute = round((time.monotonic() - t0) / 60.0, 2)
                event = {"event": "kill -9 and restart", "minute": minute, **stack.kill_and_restart()}
                kills.append(event)
                progress.write(event)
                next_kill += 60.0 * kill_every  # type: ignore[operator]
                continue
            progress.catch_up(_gen_lines(gen), samples, loads)  # the generator reports a period late
            time.sleep(min(left, 1.0, max(0.05, next_kill - time.monotonic())))
        if not stack.running():
            raise RuntimeError(f"a service died during the soak: {stack.logs(1500)}")
        samples.append(stack.sample())
        loads.append(os.getloadavg()[0])
        progress.catch_up(_gen_lines(gen), samples, loads)
    rc = gen.wait(period + 30.0 + SETTLE_S)
    lines = _gen_lines(gen)
    if rc != 0:
        raise RuntimeError(f"load generator failed (code {rc}): {gen.log_text(2000)}")
    progress.catch_up(lines, samples, loads)
    return lines


def _result(
    rows: list[dict[str, Any]],
    lines: list[dict[str, Any]],
    kills: list[dict[str, Any]],
    duration: float,
    period: float,
    kill_every: float | None,
) -> dict[str, Any]:
    plan_errors = [ln["plan_error"] for ln in lines if "plan_error" in ln]
    final = next((ln for ln in lines if "final" in ln), {})
    tot = final.get("final", {})
    lost = {
        "fixes": tot.get("fixes_published", 0) - tot.get("fixes_fused", 0),
        "frames": tot.get("frames_sent", 0) - tot.get("frames_fused", 0),
        "plans_errored": tot.get("plans_errored", len(plan_errors)),
    }
    v: dict[str, Any] = verdict(rows, period) if rows else {"verdict": "no data"}
    if kills:
        v["rss_before_each_kill_mb"] = [(k["estimator_rss_mb"], k["planner_rss_mb"]) for k in kills]
    notes = [
        f"{TARGETS} targets x {RATE_HZ:g} Hz into a real estimator process, a plan (after a new 640x480 "
        f"frame) every {PLAN_PERIOD_S:g} s from a real planner process; loopback, shared memory off",
        "fix-to-belief: from the generator's put to the first belief of its target including the fix",
        f"verdict ({v['verdict']}): slopes over the periods after the first; flat = fitted rise over the run "
        f"< {RSS_RISE_MB:g} MB RSS and < max(2 ms, {P99_RISE:g} x median p99); slopes of the last half: "
        f"{v.get('second_half_slope_per_min')}",
        f"plan errors: {len(plan_errors)}" + (f" (first: {plan_errors[0]})" if plan_errors else ""),
    ]
    if kill_every:
        notes.append(
            f"both services killed with -9 and restarted every {kill_every:g} min ({len(kills)} times), "
            f"--state-dir on; totals after settling {final.get('settle_s')} s: {tot}; lost: {lost}"
        )
    return {
        "name": "soak",
        "rows": rows,
        "verdict": v,
        "notes": notes,
        "minutes": duration / 60.0,
        "kill_every_min": kill_every,
        "kills": kills,
        "totals": tot,
        "lost": lost,
    }


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "gen":
        from mua_bench.soak_gen import gen_main

        sys.exit(gen_main(sys.argv[2:]))
    print("usage: python -m mua_bench.soak gen ... (or: mua-nbv bench soak --minutes N)")
    sys.exit(2)
