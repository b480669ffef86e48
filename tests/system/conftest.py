"""Fixtures of the system tests: real service processes on loopback, always stopped.

A service is started listening on port 0 with a ready file: it binds a free port itself and reports it
(``Services.start_service`` returns once the service has reported its endpoint and its liveliness token
is visible, or fails with the service's log). Nobody else picks a port, so none can be taken in between.
Every process started through ``services`` is stopped in the fixture's teardown (SIGTERM, then
SIGKILL), whatever the test did, and a failing test's report carries the tail of every service's log.
A test-side Zenoh session (``probe``) watches liveliness tokens and status counters of the services.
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
from system_load import cpu_hog, slow  # noqa: F401  (fixtures: a CPU hog, SIGSTOP bursts)

from bridge.net.session import ZenohSettings, open_session
from bridge.tools.procs import ServiceProcess, ServiceStartError, bridge_command


@dataclass
class Services:
    """Starts service processes; remembers them so the fixture can stop them all."""

    log_dir: Path
    prefix: str
    procs: list[ServiceProcess] = field(default_factory=list)

    def start(
        self, name: str, *args: str, prefix: tuple[str, ...] = (), ready_file: Path | None = None
    ) -> ServiceProcess:
        """Start ``python -m bridge *args --prefix P`` (no waiting; see ``start_service``)."""
        p = ServiceProcess(
            name,
            bridge_command(*args, "--prefix", self.prefix),
            self.log_dir / f"{name}.log",
            prefix=prefix,
            ready_file=ready_file,
        )
        self.procs.append(p)
        return p.start()

    def start_service(
        self,
        name: str,
        *args: str,
        listen: str = "tcp/127.0.0.1:0",
        prefix: tuple[str, ...] = (),
        timeout_s: float = 30.0,
        probe_config: str = "",
    ) -> ServiceProcess:
        """Start a service (``args[0]`` is the command) listening on ``listen`` and wait until it is alive.

        Port 0 (the default) lets the service bind a free port; ``proc.endpoints`` is what it reports.
        Raises ``ServiceStartError`` with the service's log if it exits or does not come up in time.
        ``probe_config`` is the zenoh configuration (e.g. a certificate) the liveliness check connects with.
        """
        ready = self.log_dir / f"{name}.ready"
        p = self.start(name, *args, "--listen", listen, prefix=prefix, ready_file=ready)
        endpoints = p.wait_ready(timeout_s)
        if not endpoints:
            raise ServiceStartError(f"{name} reported no endpoint; its log:\n{p.log_text(3000)}")
        if not prefix:  # inside a namespace the test side cannot reach it directly
            node = next(a for a in args if not a.startswith("-"))  # the command (after any -v)
            self._wait_alive(p, node, endpoints[0], timeout_s, probe_config)
        return p

    def _wait_alive(
        self, p: ServiceProcess, node: str, endpoint: str, timeout_s: float, zenoh_config: str = ""
    ) -> None:
        settings = ZenohSettings(connect=(endpoint,), prefix=self.prefix, zenoh_config=zenoh_config)
        with open_session(settings) as session:
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                for reply in session.liveliness().get(settings.keys.alive(node, "*"), timeout=1.0):
                    if reply.ok is not None:
                        return
                if not p.running():
                    break
                time.sleep(0.1)
        raise ServiceStartError(
            f"{p.name} (code {p.returncode()}) never declared its liveliness token on {endpoint}; its log:\n"
            f"{p.log_text(3000)}"
        )

    def log_tails(self, chars: int = 2500) -> str:
        """The tail of every service log of this test, one block per process."""
        blocks, seen = [], set()
        for p in reversed(self.procs):  # a restarted service appends to the same log: show it once
            if p.log_path in seen:
                continue
            seen.add(p.log_path)
            state = "running" if p.running() else f"exited {p.returncode()}"
            blocks.append(f"----- {p.name} ({state}): {p.log_path}\n{p.log_text(chars)}")
        return "\n".join(reversed(blocks))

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


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """A failing system test's report carries the tail of every service log it started."""
    outcome = yield
    report = outcome.get_result()
    services = getattr(item, "funcargs", {}).get("services")
    if report.failed and isinstance(services, Services) and services.procs:
        report.sections.append(("service logs (tails)", services.log_tails()))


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
def probe_factory(prefix: str) -> Iterator[Callable[..., Probe]]:
    sessions: list[Any] = []

    def make(connect: list[str], zenoh_config: str = "") -> Probe:
        settings = ZenohSettings(connect=tuple(connect), prefix=prefix, zenoh_config=zenoh_config)
        session = open_session(settings)
        sessions.append(session)
        return Probe(session, settings)

    try:
        yield make
    finally:
        for s in sessions:
            s.close()
