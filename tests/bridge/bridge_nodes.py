"""An estimator node running in a thread of the test process (shared by the bridge tests)."""

from __future__ import annotations

import threading
from typing import Any

from bridge.net.session import ZenohSettings
from bridge.nodes.estimator import EstimatorNode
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


def start_node(endpoint: str, config: SmootherConfig | None = None, **kw: Any) -> RunningNode:
    settings = ZenohSettings(listen=(endpoint,))
    return RunningNode(EstimatorNode(settings, config or SmootherConfig(), "test", **kw))
