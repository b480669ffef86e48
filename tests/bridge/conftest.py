"""Fixtures of the bridge tests: a free loopback port per test, real Zenoh sessions, a running estimator."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from bridge_nodes import RunningNode, start_node

from bridge.nodes.session import ZenohSettings, open_session
from bridge.tools.procs import free_tcp_port, tcp_endpoint


@pytest.fixture
def endpoint() -> str:
    return tcp_endpoint("127.0.0.1", free_tcp_port())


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
