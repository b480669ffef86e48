"""Test-side ROS 2 participants (rclpy, own context) for the native node's system tests."""

from __future__ import annotations

import queue
import threading
import time
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy


class RosSide:
    """One rclpy node spinning in a thread; raw subscriptions collect serialized messages in queues."""

    def __init__(self, name: str) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def publisher(self, msgtype: Any, topic: str, sensor: bool = True) -> Any:
        rel = ReliabilityPolicy.BEST_EFFORT if sensor else ReliabilityPolicy.RELIABLE
        return self.node.create_publisher(msgtype, topic, QoSProfile(depth=10, reliability=rel))

    def collect(self, msgtype: Any, topic: str) -> queue.Queue[bytes]:
        """Every message on ``topic`` as CDR bytes (reliable subscriptions match reliable publishers)."""
        q: queue.Queue[bytes] = queue.Queue()
        self.node.create_subscription(msgtype, topic, q.put, QoSProfile(depth=100), raw=True)
        return q

    def wait_matched(self, pub: Any, timeout_s: float = 20.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pub.get_subscription_count() > 0:
                return True
            time.sleep(0.05)
        return False

    def wait_publisher(self, topic: str, timeout_s: float = 20.0) -> bool:
        """True once some publisher of ``topic`` is in the graph (and half a second for matching)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.node.get_publishers_info_by_topic(topic):
                time.sleep(0.5)
                return True
            time.sleep(0.05)
        return False

    def call(self, srvtype: Any, name: str, request: Any, timeout_s: float) -> Any:
        """A service call, bounded: the response or None."""
        client = self.node.create_client(srvtype, name)
        if not client.wait_for_service(timeout_sec=timeout_s):
            return None
        future = client.call_async(request)
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        done.wait(timeout_s)
        return future.result() if future.done() else None

    def topics(self) -> dict[str, list[str]]:
        return dict(self.node.get_topic_names_and_types())

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        self.context.shutdown()


def drain(q: queue.Queue[bytes], n: int, timeout_s: float) -> list[bytes]:
    """Up to ``n`` items of ``q`` within ``timeout_s``."""
    out: list[bytes] = []
    deadline = time.monotonic() + timeout_s
    while len(out) < n and (left := deadline - time.monotonic()) > 0:
        try:
            out.append(q.get(timeout=left))
        except queue.Empty:
            break
    return out
