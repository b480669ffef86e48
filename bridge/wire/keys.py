"""Key expressions of the v1 wire contract (docs/wire.md), under a configurable prefix.

Every id is one key chunk (no ``/`` and no wildcard characters) or exactly ``"*"`` for the wildcard
variant used by subscribers, e.g. ``Keys().position("*") == "mua/v1/target/*/position"``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from bridge.errors import CodecError

WIRE_KEY_VERSION = "v1"

# One key chunk: zenoh forbids empty chunks and reserves * $ ? #; we also keep ids printable.
_CHUNK = re.compile(r"^[A-Za-z0-9_.:@+=,%~-]+$")


def check_id(value: str, what: str = "id", allow_wildcard: bool = True) -> str:
    """``value`` if it is a valid single key chunk (or ``"*"`` when allowed), else ``CodecError``."""
    if not isinstance(value, str):
        raise CodecError("bad_key", f"{what} must be a string, got {type(value).__name__}")
    if allow_wildcard and value == "*":
        return value
    if len(value) > 128 or not _CHUNK.match(value):
        raise CodecError("bad_key", f"{what} {value!r} is not a single key chunk of [A-Za-z0-9_.:@+=,%~-]")
    return value


@dataclass(frozen=True)
class Keys:
    """Key expressions under ``prefix`` (one or more chunks, no wildcards) and the version chunk."""

    prefix: str = "mua"

    def __post_init__(self) -> None:
        chunks = self.prefix.split("/")
        for chunk in chunks:
            check_id(chunk, "prefix chunk", allow_wildcard=False)

    @property
    def root(self) -> str:
        """``{prefix}/v1``."""
        return f"{self.prefix}/{WIRE_KEY_VERSION}"

    def _target(self, target_id: str, leaf: str) -> str:
        return f"{self.root}/target/{check_id(target_id, 'target id')}/{leaf}"

    def _robot(self, robot_id: str, leaf: str) -> str:
        return f"{self.root}/robot/{check_id(robot_id, 'robot id')}/{leaf}"

    def position(self, target_id: str) -> str:
        """Position measurements of a target (source -> estimator)."""
        return self._target(target_id, "position")

    def pose(self, target_id: str) -> str:
        """Map-pose measurements of a target (planner registration -> estimator)."""
        return self._target(target_id, "pose")

    def belief(self, target_id: str) -> str:
        """Current + one-step predictive belief (estimator -> planners)."""
        return self._target(target_id, "belief")

    def belief_at(self, target_id: str) -> str:
        """Queryable: ``?t=<s>`` -> belief at that time."""
        return self._target(target_id, "belief/at")

    def odom(self, target_id: str) -> str:
        """ROS 2 ``nav_msgs/msg/Odometry`` CDR mirror of the belief."""
        return self._target(target_id, "odom")

    def depth(self, robot_id: str) -> str:
        """Depth frames of a robot (robot/sim -> planner)."""
        return self._robot(robot_id, "depth")

    def plan(self, robot_id: str) -> str:
        """Queryable on the planner: plan request -> plan reply."""
        return self._robot(robot_id, "plan")

    def fusion(self, robot_id: str) -> str:
        """Per-frame fusion outcomes of a robot's depth frames (planner -> robot/sim)."""
        return self._robot(robot_id, "fusion")

    def status(self, node: str, node_id: str) -> str:
        """Periodic JSON status counters of a node."""
        return f"{self.root}/status/{check_id(node, 'node')}/{check_id(node_id, 'node id')}"

    def alive(self, node: str, node_id: str) -> str:
        """Liveliness token of a node."""
        return f"{self.root}/alive/{check_id(node, 'node')}/{check_id(node_id, 'node id')}"

    def _parse(self, key: str, kind: str) -> tuple[str, str]:
        head = f"{self.root}/{kind}/"
        if not isinstance(key, str) or not key.startswith(head):
            raise CodecError("bad_key", f"{key!r} is not under {head}")
        rest = key[len(head) :]
        ident, sep, leaf = rest.partition("/")
        if not sep or not leaf:
            raise CodecError("bad_key", f"{key!r} has no leaf after the {kind} id")
        check_id(ident, f"{kind} id", allow_wildcard=False)
        return ident, leaf

    def parse_target(self, key: str) -> str:
        """The target id of any ``{prefix}/v1/target/{id}/...`` key; ``CodecError("bad_key")`` otherwise."""
        return self._parse(str(key), "target")[0]

    def parse_robot(self, key: str) -> str:
        """The robot id of any ``{prefix}/v1/robot/{id}/...`` key; ``CodecError("bad_key")`` otherwise."""
        return self._parse(str(key), "robot")[0]

    def parse_alive(self, key: str) -> tuple[str, str]:
        """``(node, node_id)`` of a liveliness key ``{prefix}/v1/alive/{node}/{id}``."""
        node, leaf = self._parse(str(key), "alive")
        check_id(leaf, "node id", allow_wildcard=False)
        return node, leaf
