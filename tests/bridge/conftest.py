"""Fixtures of the bridge tests: a private endpoint per test, real Zenoh sessions, a running estimator.

The endpoint is a Unix socket in a directory of this test only: nothing else can take it between the
moment a test names it and the moment a node binds it (a TCP port picked in advance could be).
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from typing import Any

import pytest
from bridge_nodes import RunningNode, start_node

from bridge.net.session import ZenohSettings, open_session


@pytest.fixture
def endpoint() -> Iterator[str]:
    # A short directory under /tmp: a socket path must stay under 108 bytes.
    with tempfile.TemporaryDirectory(prefix="muaz") as d:
        yield f"unixsock-stream/{d}/zenoh.sock"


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
