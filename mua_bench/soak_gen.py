"""The soak's load generator (``python -m mua_bench.soak gen ...``, started by ``mua_bench.soak.run``).

Fixes for ``TARGETS`` targets at ``RATE_HZ`` each through the advanced publishers the real sources use;
every ``plan_period`` s a fix for the robot's own target, a 640x480 depth frame and a timed plan. One JSON
line per period: fixes sent and answered, fix-to-belief percentiles, plans, and the running totals the
kill mode judges by: fixes published and fused (the newest belief's ``seq`` per target counts the fixes
its track holds, restored from the estimator's checkpoint after a restart), frames sent and fused (the
planner's status), frames sent again to a restarted planner, plan errors, and the services' own loss
counters of their current lifetime. After the last period it waits (bounded) for the totals to settle
and prints one ``final`` line.

Frames: a restarted planner restores its map from its checkpoint (``--state-dir``) and gets the newest
``RESEND_FRAMES`` frames again (the ones it already holds are refused as duplicates), as the real planner
client does with a whole episode; bounded here because a 2-hour soak's frames would be 1.7 GB.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import threading
import time
from typing import Any

import numpy as np

TARGETS, RATE_HZ, PLAN_PERIOD_S = 10, 20.0, 5.0
RESEND_FRAMES = 12  # a minute of frames: more than a checkpoint interval plus a restart
SETTLE_S = 90.0  # bound on the wait for the totals after the last period


def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 3) if values else None


class _Seen:
    """Subscriber callbacks: beliefs per target (``(current.t, receipt)``, newest ``seq``) and the newest
    status of each service. Callbacks only record."""

    def __init__(self) -> None:
        self.got: dict[str, list[tuple[float, float]]] = {}
        self.seq: dict[str, int] = {}
        self.status: dict[str, dict[str, Any]] = {}

    def on_belief(self, sample: Any) -> None:
        now = time.monotonic()
        try:
            doc = json.loads(sample.payload.to_bytes())
            tid = str(doc["target_id"])
            self.got.setdefault(tid, []).append((float(doc["current"]["t"]), now))
            self.seq[tid] = max(self.seq.get(tid, 0), int(doc["seq"]))
        except (ValueError, KeyError, TypeError):
            pass

    def on_status(self, node: str) -> Any:
        def record(sample: Any) -> None:
            try:
                self.status[node] = json.loads(sample.payload.to_bytes())
            except ValueError:
                pass

        return record


def _lifetime_counters(status: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The services' loss counters since their last start (they restart from zero after a kill)."""
    est = status.get("estimator", {}).get("counters", {})
    pln = status.get("planner", {}).get("counters", {})
    keys_e = ("missed", "missed_transport", "duplicate", "dropped_oldest", "cache_recovered")
    out = {f"est_{k}": est.get(k, 0) for k in keys_e}
    out["est_restored"] = est.get("checkpoint.restored", 0)
    out.update({f"est_{k.replace('.', '_')}": v for k, v in est.items() if k.startswith("rejected")})
    out.update({f"planner_{k.replace('.', '_')}": v for k, v in pln.items() if k.startswith("depth.")})
    return out


def gen_main(argv: list[str]) -> int:
    """The load generator: fixes at a fixed rate, a plan every ``plan_period`` s, a JSON line per period."""
    p = argparse.ArgumentParser(prog="bench_soak gen")
    p.add_argument("--connect", action="append", required=True)
    p.add_argument("--prefix", required=True)
    p.add_argument("--duration", type=float, required=True)
    p.add_argument("--period", type=float, default=60.0)
    p.add_argument("--plan-period", type=float, default=PLAN_PERIOD_S)
    p.add_argument("--estimator-id", default="soak")
    p.add_argument("--planner-id", default="p0")
    args = p.parse_args(argv)

    from bridge.clients.position_source import PositionSource
    from bridge.net.history import cache_samples
    from bridge.net.session import ZenohSettings, open_session
    from bridge.tools.sim_node import wait_for_services
    from bridge.wire import codecs
    from mua_bench.estimator_load import cover_latencies

    settings = ZenohSettings(connect=tuple(args.connect), prefix=args.prefix)
    keys = settings.keys
    ids = [f"soak{j}" for j in range(TARGETS)]
    rng = np.random.default_rng(0)
    seen = _Seen()
    with open_session(settings) as session:
        wait_for_services(session, settings, 30.0)
        subs = [
            session.declare_subscriber(keys.belief("*"), seen.on_belief),
            session.declare_subscriber(
                keys.status("estimator", args.estimator_id), seen.on_status("estimator")
            ),
            session.declare_subscriber(keys.status("planner", args.planner_id), seen.on_status("planner")),
        ]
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
        planner = _Planner(session, keys, "cam", args.plan_period)
        sent: dict[str, list[tuple[float, float]]] = {}
        n_periods = max(1, round(args.duration / args.period))
        t0 = time.monotonic()
        planner.start()
        k = 0

        def totals() -> dict[str, Any]:
            robot = seen.status.get("planner", {}).get("robots", {}).get("cam", {})
            return {
                "fixes_published": k * TARGETS,
                "fixes_fused": sum(seen.seq.get(tid, 0) for tid in ids),
                "frames_sent": planner.sent,
                "frames_fused": int(robot.get("frames_fused", 0)),
                "frames_resent": planner.resent,
                "plans_errored": planner.errors,
                **_lifetime_counters(seen.status),
            }

        def report(period: int) -> None:
            """Period ``period`` (0-based), reported one period late: its last beliefs have arrived."""
            lo, hi = t0 + period * args.period, t0 + (period + 1) * args.period
            window = {tid: [f for f in fx if lo <= f[1] < hi] for tid, fx in sent.items()}
            lat = cover_latencies(window, seen.got)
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
                "totals": totals(),
            }
            print(json.dumps(row), flush=True)
            for fx in sent.values():  # bounded memory: what the reported period held is forgotten
                fx[:] = [f for f in fx if f[1] >= hi]
            for bl in seen.got.values():  # in place (the callback appends to these lists meanwhile)
                del bl[: sum(1 for b in list(bl) if b[1] < hi - 1.0)]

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
        planner.stop()  # no new frames: what was sent can settle
        time.sleep(1.0)  # the last fixes' beliefs arrive
        report(n_periods - 1)
        deadline = time.monotonic() + SETTLE_S
        while time.monotonic() < deadline:
            tot = totals()
            if tot["fixes_fused"] >= tot["fixes_published"] and tot["frames_fused"] >= tot["frames_sent"]:
                break
            time.sleep(1.0)
        print(json.dumps({"final": totals(), "settle_s": round(SETTLE_S - (deadline - time.monotonic()), 1)}))
        planner.close()
        for s in sources:
            s.close()
        for sub in subs:
            sub.undeclare()
    return 0


class _Planner:
    """A thread: every ``period_s`` a fix for the robot's target, a 640x480 frame, then a timed plan.

    A planner that (re)appears gets the newest ``RESEND_FRAMES`` frames again before the next one."""

    def __init__(self, session: Any, keys: Any, robot: str, period_s: float) -> None:
        from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
        from bridge.net.presence import Presence

        self.est = ZenohEstimatorPort(session, keys, robot, timeout_s=10.0)
        self.plan = ZenohPlannerPort(session, keys, robot, timeout_s=30.0, retries=0)
        self.depth = session.declare_publisher(keys.depth(robot))
        self.presence = Presence(session, keys, "planner")
        self._generation = self.presence.generation
        self.window: collections.deque[bytes] = collections.deque(maxlen=RESEND_FRAMES)
        self.period_s = period_s
        self.plans: list[tuple[float, float]] = []  # (start time, plan ms)
        self.errors = 0
        self.sent = 0
        self.resent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _send_frame(self, payload: bytes) -> None:
        from bridge.net.presence import wait_matched

        generation = self.presence.generation
        # As the planner client does: resend once the new planner's depth subscriber is matched (a put
        # before that goes nowhere); not matched yet: the next frame tries again.
        if generation != self._generation and self.presence.alive and wait_matched(self.depth, 10.0):
            self._generation = generation
            for old in self.window:  # duplicates of what the restored map holds are refused by seq
                self.depth.put(old)
            self.resent += len(self.window)
        self.window.append(payload)
        self.depth.put(payload)
        self.sent += 1

    def _run(self) -> None:
        from bridge.wire import codecs
        from mua_bench.ingest import _vga_frame
        from planner import PlanRequest

        n = 0
        while not self._stop.wait(0.0 if n == 0 else self.period_s):
            t_plan = float(n) * self.period_s
            try:
                self.est.update(t_plan, np.array([0.1 * n, 0.0]))
                self._send_frame(codecs.encode_depth(_vga_frame(t_plan, n)))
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

    def close(self) -> None:
        self.depth.undeclare()
        self.presence.close()
        self.est.close()
        self.plan.close()
