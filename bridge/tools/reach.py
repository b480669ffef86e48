"""Whether a session reached anybody: the zenoh peers and routers it is connected to, with a bounded wait.

zenoh keeps retrying an endpoint that refuses (or fails the TLS handshake) and says nothing at the
default level, so a command that must reach somebody (``replay``, ``ros``) asks here and ends with a
one-line reason instead of running silently.
"""

from __future__ import annotations

import threading
import time
from typing import Any


def connected_nodes(session: Any) -> int:
    """How many zenoh peers and routers ``session`` is connected to now."""
    return len(list(session.info.peers_zid())) + len(list(session.info.routers_zid()))


def wait_connected(
    session: Any, timeout_s: float, stop: threading.Event | None = None, poll_s: float = 0.05
) -> bool:
    """True once ``session`` is connected to a peer or router; False after ``timeout_s`` or on ``stop``."""
    deadline = time.monotonic() + timeout_s
    while True:
        if connected_nodes(session):
            return True
        if time.monotonic() >= deadline or (stop is not None and stop.is_set()):
            return False
        time.sleep(poll_s)
