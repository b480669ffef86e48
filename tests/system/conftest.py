"""Fixtures of the system tests: real service processes on free loopback ports, always stopped.

Every process started through ``services`` is stopped in the fixture's teardown (SIGTERM, then
SIGKILL), whatever the test did. A test-side Zenoh session (``probe``) watches liveliness tokens and
status counters of the services.
"""

from __future__ import annotations

import json
import queue
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from bridge.nodes.session import ZenohSettings, open_session
from bridge.tools.procs import ServiceProcess, bridge_command, free_tcp_port, tcp_endpoint


@dataclass
class Services:
    """Starts service processes; remembers them so the fixture can stop them all."""

    log_dir: Path
    prefix: str
    procs: list[ServiceProcess] = field(default_factory=list)

    def start(self, name: str, *args: str, prefix: tuple[str, ...] = ()) -> ServiceProcess:
        p = ServiceProcess(
            name, bridge_command(*args, "--prefix", self.prefix), self.log_dir / f"{name}.log", prefix=prefix
        )
        self.procs.append(p)
        return p.start()

    def start_sim(
        self, connect: tuple[str, ...], config: str | Path, *extra: str, prefix: tuple[str, ...] = ()
    ) -> ServiceProcess:
        """``mua-nbv sim --connect EP ... --config FILE *extra`` (the simulator as a service client)."""
        args = [a for ep in connect for a in ("--connect", ep)]
        return self.start("sim", "sim", *args, "--config", str(config), *extra, prefix=prefix)

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            p.stop(5.0)


@pytest.fixture
def prefix() -> str:
    """A key prefix of this test only, so concurrent runs and leftovers never mix."""
    return f"muat{uuid.uuid4().hex[:10]}"


@pytest.fixture
def services(tmp_path: Path, prefix: str) -> Iterator[Services]:
    s = Services(tmp_path / "logs", prefix)
    try:
        yield s
    finally:
        s.stop_all()


@pytest.fixture
def endpoints() -> dict[str, str]:
    """Free loopback endpoints for the estimator and the planner."""
    e, p = free_tcp_port(), free_tcp_port()
    while p == e:
        p = free_tcp_port()
    return {"estimator": tcp_endpoint("127.0.0.1", e), "planner": tcp_endpoint("127.0.0.1", p)}


class Probe:
    """A test-side Zenoh session: liveliness and status of the services."""

    def __init__(self, session: Any, settings: ZenohSettings) -> None:
        self.session = session
        self.keys = settings.keys

    def wait_alive(self, node: str, timeout_s: float = 20.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for reply in self.session.liveliness().get(self.keys.alive(node, "*"), timeout=1.0):
                if reply.ok is not None:
                    return True
            time.sleep(0.1)
        return False

    def status(
        self,
        node: str,
        node_id: str,
        timeout_s: float = 5.0,
        until: Callable[[dict[str, Any]], bool] | None = None,
    ) -> dict[str, Any]:
        """The next status of ``node/node_id`` (the first satisfying ``until`` when given)."""
        q: queue.Queue[Any] = queue.Queue()
        sub = self.session.declare_subscriber(self.keys.status(node, node_id), q.put)
        try:
            deadline = time.monotonic() + timeout_s
            last: dict[str, Any] = {}
            while (left := deadline - time.monotonic()) > 0:
                try:
                    sample = q.get(timeout=left)
                except queue.Empty:
                    break
                last = json.loads(sample.payload.to_bytes())
                if until is None or until(last):
                    return last
            raise AssertionError(f"no matching status of {node}/{node_id} within {timeout_s} s; last: {last}")
        finally:
            sub.undeclare()


@pytest.fixture
def probe_factory(prefix: str) -> Iterator[Callable[[list[str]], Probe]]:
    sessions: list[Any] = []

    def make(connect: list[str]) -> Probe:
        settings = ZenohSettings(connect=tuple(connect), prefix=prefix)
        session = open_session(settings)
        sessions.append(session)
        return Probe(session, settings)

    try:
        yield make
    finally:
        for s in sessions:
            s.close()
