"""Fixtures of the bridge tests: a free loopback port per test, real Zenoh sessions, a running estimator."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator
from typing import Any

import pytest

from bridge.nodes.estimator import EstimatorNode
from bridge.nodes.session import ZenohSettings, open_session
from estimator import SmootherConfig


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


class RunningNode:
    """An ``EstimatorNode`` running in a thread; ``stop()`` joins it."""

    def __init__(self, node: EstimatorNode) -> None:
        self.node = node
        self.stop_event = threading.Event()
        self.errors: list[BaseException] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        assert node.ready.wait(10.0), "estimator node did not become ready"

    def _run(self) -> None:
        try:
            self.node.run(self.stop_event)
        except BaseException as exc:  # surfaced by stop()
            self.errors.append(exc)

    def stop(self) -> None:
        self.stop_event.set()
        self.thread.join(10.0)
        assert not self.thread.is_alive(), "estimator node did not stop"
        assert not self.errors, self.errors


def start_node(endpoint: str, config: SmootherConfig | None = None, **kw: Any) -> RunningNode:
    settings = ZenohSettings(listen=(endpoint,))
    return RunningNode(EstimatorNode(settings, config or SmootherConfig(), "test", **kw))


@pytest.fixture
def estimator(endpoint: str) -> Iterator[RunningNode]:
    running = start_node(endpoint, status_period_s=0.2)
    try:
        yield running
    finally:
        running.stop()


@pytest.fixture
def client(endpoint: str, estimator: RunningNode) -> Iterator[Any]:
    """A second real session connected to the estimator's endpoint."""
    with open_session(ZenohSettings(connect=(endpoint,))) as session:
        yield session
