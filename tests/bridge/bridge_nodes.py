"""An estimator node running in a thread of the test process (shared by the bridge tests)."""

from __future__ import annotations

import threading
from typing import Any

from bridge.net.session import ZenohSettings
from bridge.nodes.estimator import EstimatorNode
from bridge.nodes.estimator_settings import EstimatorNodeConfig
from estimator import SmootherConfig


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


#: What the tests' nodes change from the service's defaults unless a test says otherwise: a belief after
#: every fix (the tests count beliefs per fix; the service coalesces a backlog of 64) and no wait for a
#: first peer (a test starts the node before any peer; the service waits up to 2 s).
TEST_NODE = {"coalesce_max": 1, "peer_wait_s": 0.0}


def start_node(endpoint: str, config: SmootherConfig | None = None, **kw: Any) -> RunningNode:
    """A node listening on ``endpoint``; ``kw`` are ``EstimatorNodeConfig`` fields over ``TEST_NODE``."""
    settings = ZenohSettings(listen=(endpoint,))
    node_cfg = EstimatorNodeConfig(**{**TEST_NODE, **kw})
    return RunningNode(EstimatorNode(settings, config or SmootherConfig(), "test", node_cfg))
