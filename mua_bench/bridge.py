"""Bridge benchmark: Zenoh latencies on loopback, shared memory off, across real processes.

Stages (each a function in ``STAGES``; add one to extend the benchmark):

- ``belief pub->sub``: a publisher in a child process puts encoded belief messages (~1 KB) stamped
  with ``CLOCK_MONOTONIC`` (shared by the processes of one host); this process receives and decodes them.
  One-way latency, transport + decode.
- ``position->belief``: this process publishes a position to a real ``mua-nbv estimator`` process and
  waits for the belief it answers with: transport both ways + decode + isam2 update + encode.
- ``belief/at query``: a ``belief/at?t=`` query to the estimator process, until the reply is decoded.

Sessions are peers with explicit loopback endpoints, scouting off (``ZenohSettings`` defaults).
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import struct
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bridge.net.presence import wait_matched
from bridge.net.session import ZenohSettings, listening, open_session
from bridge.tools.procs import ServiceProcess, bridge_command, running
from bridge.wire import codecs
from bridge.wire.keys import Keys

_STAMP = struct.Struct("<q")


def latency_row(stage: str, samples_ms: list[float], **extra: Any) -> dict[str, Any]:
    """One benchmark row: p50, p99 and max of ``samples_ms`` (ms) and their count."""
    a = np.asarray(samples_ms, dtype=float)
    return {
        "stage": stage,
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "n": int(a.size),
        "max_ms": float(a.max()),
        **extra,
    }


def _sample_belief_payload() -> bytes:
    from estimator.belief import Belief

    rng = np.random.default_rng(0)
    A = rng.standard_normal((4, 4))
    cur = Belief(t=12.0, mean=rng.standard_normal(4), cov=A @ A.T, q_c=0.01, backend="isam2")
    return codecs.encode_belief(codecs.BeliefMsg(cur, cur.predict(13.0), 12, "isam2", "bench"))


def _publisher_main(endpoint: str, n: int, period_s: float) -> None:
    """Child process: put ``n`` stamped belief payloads to whoever subscribes at ``endpoint``."""
    keys = Keys()
    payload = _sample_belief_payload()
    with open_session(ZenohSettings(connect=(endpoint,))) as session:
        pub = session.declare_publisher(keys.belief("bench"))
        wait_matched(pub, 20.0)
        for _ in range(n):
            pub.put(payload, encoding=codecs.BELIEF_ENCODING, attachment=_STAMP.pack(time.monotonic_ns()))
            time.sleep(period_s)
        time.sleep(0.2)  # let the last samples leave before the session closes


@dataclass
class Context:
    """What the stages share: this process's session, its endpoint, the estimator process's keys."""

    session: Any
    listen_endpoint: str
    keys: Keys
    n: int
    warmup: int


def stage_belief_pubsub(ctx: Context) -> dict[str, Any]:
    received: queue.Queue[float] = queue.Queue()

    def on_sample(sample: Any) -> None:
        codecs.decode_belief(sample.payload.to_bytes())
        sent = _STAMP.unpack(sample.attachment.to_bytes())[0]
        received.put((time.monotonic_ns() - sent) / 1e6)

    sub = ctx.session.declare_subscriber(ctx.keys.belief("bench"), on_sample)
    total = ctx.n + ctx.warmup
    child = mp.get_context("spawn").Process(target=_publisher_main, args=(ctx.listen_endpoint, total, 0.002))
    child.start()
    try:
        lat = [received.get(timeout=30.0) for _ in range(total)][ctx.warmup :]
    finally:
        child.join(30.0)
        if child.is_alive():
            child.kill()
        sub.undeclare()
    return latency_row(
        "belief pub->sub (one-way, 2 processes)", lat, payload_bytes=len(_sample_belief_payload())
    )


def stage_position_to_belief(ctx: Context) -> dict[str, Any]:
    beliefs: queue.Queue[int] = queue.Queue()
    target = "bench-rt"
    sub = ctx.session.declare_subscriber(
        ctx.keys.belief(target), lambda s: beliefs.put(codecs.decode_belief(s.payload.to_bytes()).seq)
    )
    import zenoh

    pub = ctx.session.declare_publisher(
        ctx.keys.position(target),
        encoding=codecs.POSITION_JSON_ENCODING,
        congestion_control=zenoh.CongestionControl.BLOCK,
    )
    if not wait_matched(pub, 20.0):
        raise TimeoutError("bench: timed out waiting for the estimator's position subscriber")
    lat = []
    try:
        for k in range(ctx.n + ctx.warmup):
            payload = codecs.encode_position(codecs.PositionMsg(t=float(k), x=0.5 * k, y=0.01 * k))
            t0 = time.perf_counter()
            pub.put(payload)
            seq = beliefs.get(timeout=10.0)
            dt = (time.perf_counter() - t0) * 1e3
            assert seq == k + 1, f"belief seq {seq} for measurement {k}"
            if k >= ctx.warmup:
                lat.append(dt)
    finally:
        pub.undeclare()
        sub.undeclare()
    return latency_row("position->belief via estimator (isam2 update incl.)", lat)


def stage_belief_at(ctx: Context) -> dict[str, Any]:
    # Uses the track stage_position_to_belief left behind (latest t = n + warmup - 1).
    latest = float(ctx.n + ctx.warmup - 1)
    lat = []
    for k in range(ctx.n + ctx.warmup):
        selector = f"{ctx.keys.belief_at('bench-rt')}?t={latest + 0.5 + 0.001 * k!r}"
        t0 = time.perf_counter()
        replies = list(ctx.session.get(selector, timeout=10.0))
        belief = codecs.decode_belief_single(replies[0].ok.payload.to_bytes())
        dt = (time.perf_counter() - t0) * 1e3
        assert len(replies) == 1 and belief.t > latest
        if k >= ctx.warmup:
            lat.append(dt)
    return latency_row("belief/at query round trip (2 processes)", lat)


#: Stages in the order they run; each takes the shared context and returns one row.
STAGES: list[Callable[[Context], dict[str, Any]]] = [
    stage_belief_pubsub,
    stage_position_to_belief,
    stage_belief_at,
]


def _wait(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(f"bench: timed out waiting for {what}")
        time.sleep(0.01)


def run(quick: bool = False) -> dict[str, Any]:
    """p50/p99 of every stage; an estimator process is started and stopped here."""
    n, warmup = (20, 3) if quick else (1000, 20)
    keys = Keys()
    rows = []
    with tempfile.TemporaryDirectory(prefix="mua-bench-") as tmp:
        # The estimator binds a free port itself and reports it; so does this process's session.
        proc = ServiceProcess(
            "estimator",
            bridge_command("estimator", "--listen", "tcp/127.0.0.1:0", "--node-id", "bench"),
            Path(tmp) / "estimator.log",
            ready_file=Path(tmp) / "estimator.ready",
        )
        with running(proc, stop_timeout_s=15.0):
            est_ep = proc.wait_ready(30.0)[0]
            settings = ZenohSettings(listen=("tcp/127.0.0.1:0",), connect=(est_ep,))
            with open_session(settings) as session:
                _wait(
                    lambda: bool(
                        list(session.liveliness().get(keys.alive("estimator", "bench"), timeout=1.0))
                    ),
                    30.0,
                    "the estimator process",
                )
                own_ep = listening(session)[0]
                ctx = Context(session=session, listen_endpoint=own_ep, keys=keys, n=n, warmup=warmup)
                rows = [stage(ctx) for stage in STAGES]
    return {
        "name": "bridge",
        "rows": rows,
        "notes": [
            "loopback TCP between separate processes, Zenoh peers with explicit endpoints, "
            "multicast scouting off, shared memory off",
            f"{n} samples per stage after {warmup} warm-up; one-way latency uses CLOCK_MONOTONIC, "
            "shared by the processes of this host",
            "the machine is shared by other developers' jobs: tails (p99) are sensitive to their load",
        ],
    }
