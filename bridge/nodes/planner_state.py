"""The planner service's configuration and the state it keeps between inputs: the belief stream,
waiting frames and plans.

Plain data and pure helpers (no session, no threads); ``bridge.nodes.planner`` drives them from its loop.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from bridge.errors import BridgeError, CodecError

if TYPE_CHECKING:
    import zenoh

    from bridge.nodes.counters import Counters
    from estimator.belief import Belief
    from mapping import DepthFrame
    from planner import PlanningSession, PlanRequest, PlanResult

log = logging.getLogger("bridge.nodes.planner")

#: Beliefs kept per target (the stream and query answers); enough for a few episodes' frames.
_BELIEFS_PER_TARGET = 256
_MAX_TARGETS = 8


class BeliefCache:
    """The belief stream per target, by exact time (the estimator's answer to each measurement)."""

    def __init__(self) -> None:
        self._stream: OrderedDict[str, OrderedDict[float, Belief]] = OrderedDict()

    def add(self, target_id: str, b: Belief) -> None:
        per = self._stream.setdefault(target_id, OrderedDict())
        self._stream.move_to_end(target_id)
        per[b.t] = b
        while len(per) > _BELIEFS_PER_TARGET:
            per.popitem(last=False)
        while len(self._stream) > _MAX_TARGETS:
            self._stream.popitem(last=False)

    def exact(self, target_id: str, t_s: float) -> Belief | None:
        """The stream belief with exactly this ``t``."""
        per = self._stream.get(target_id)
        return None if per is None else per.get(t_s)

    def predicted_to(self, target_id: str, t_s: float) -> Belief | None:
        """The latest stream belief at or before ``t_s`` propagated to ``t_s`` (the degraded fallback)."""
        best: Belief | None = None
        for b in self._stream.get(target_id, OrderedDict()).values():
            if b.t <= t_s and (best is None or b.t > best.t):
                best = b
        return None if best is None else best.predict(t_s)


@dataclass
class Link:
    """The node's zenoh session while ``run`` holds it open (None before and after), shared by the stages."""

    session: zenoh.Session | None = None


def reject(counters: Counters, kind: str, exc: CodecError | BridgeError) -> None:
    """Count a refused ``kind`` input by its reason and log one line (warning for the first few only)."""
    reason = getattr(exc, "reason", "bad_input")
    counters.reject(reason, prefix=f"{kind}.")
    # One line per rejection, but only the first few at warning level (a flood must not flood logs).
    level = logging.WARNING if counters[f"{kind}.rejected"] <= 5 else logging.DEBUG
    log.log(level, "planner: rejected %s payload: %s", kind, exc)


@dataclass
class PendingFrame:
    frame: DepthFrame
    t_rx: float
    index: int = 0  # the frame's number for its robot (1, 2, ... in arrival order)
    target_id: str | None = None  # the target the frame names (its ``target=`` attachment), if any
    next_query: float = 0.0
    query: int | None = None  # the belief/at query in flight for this frame


@dataclass
class PendingPlan:
    query: zenoh.Query
    robot_id: str
    request: PlanRequest
    episode_id: str
    frames_expected: int | None
    t_rx: float
    queries: tuple[int, ...] = ()  # belief/at at t_s and at t_exec_s, once asked
    answers: list[Any] = field(default_factory=lambda: [None, None])  # their answers as they arrive
    ready: Any = None  # a joint plan's member: (robot, beliefs) once it may go ahead (``planner_joint``)


@dataclass
class RobotState:
    session: PlanningSession
    pending: list[PendingFrame] = field(default_factory=list)  # decoded, waiting for a belief (one at most)
    frames_handled: int = 0  # fused, or dropped with a counted reason
    frames_fused: int = 0
    pose_seq: int = 0  # seq of this robot's next published registration
    target_id: str | None = None  # the target of its last fused frame (None: none fused yet)


def parse_frames_attachment(attachment: zenoh.ZBytes | None) -> int | None:
    """``frames=<n>`` from a plan query's attachment (None when absent); ``CodecError`` when malformed."""
    if attachment is None:
        return None
    text = attachment.to_bytes().decode("ascii", "replace")
    key, sep, value = text.partition("=")
    if key != "frames" or not sep or not value.isdigit() or len(value) > 9:
        raise CodecError("bad_attachment", f"plan attachment must be frames=<n>, got {text[:40]!r}")
    return int(value)


def parse_target_attachment(attachment: zenoh.ZBytes | None) -> str | None:
    """``target=<id>`` from a depth sample's attachment (None when absent); ``CodecError`` when malformed."""
    from bridge.wire.keys import check_id

    if attachment is None:
        return None
    text = attachment.to_bytes().decode("ascii", "replace")
    key, sep, value = text.partition("=")
    if key != "target" or not sep or len(value) > 128:
        raise CodecError("bad_attachment", f"depth attachment must be target=<id>, got {text[:40]!r}")
    try:
        return check_id(value, "target", allow_wildcard=False)
    except CodecError as exc:  # one reason for the counter
        raise CodecError("bad_attachment", f"depth attachment: {exc}") from None


def mark_degraded(result: PlanResult, reason: str) -> PlanResult:
    """The same result flagged ``degraded`` with ``reason`` (fields as the planner defines them)."""
    names = {f.name for f in dataclasses.fields(result)}
    changes: dict[str, Any] = {"degraded": True}
    if "degraded_reason" in names:
        changes["degraded_reason"] = reason
    return dataclasses.replace(result, **changes)


@dataclass(frozen=True)
class PlannerNodeConfig:
    """Service behaviour (middleware timing), apart from the map and planner algorithm parameters."""

    target_id: str | None = None  # None: the target id equals the robot id (the episode id)
    #: "robot": one map per robot id; "target": one map per target, fused from every robot's frames
    maps: str = "robot"
    joint_wait_s: float = 0.5  # a joint plan waits this long for its teammates' requests
    joint_separation_m: float = 1.0  # least distance between teammates' chosen poses and paths (m)
    belief_query_timeout_s: float = 1.0
    belief_retry_s: float = 0.5  # a frame with no belief at all asks again this often ...
    frame_wait_s: float = 5.0  # ... and is dropped after this long
    plan_frames_wait_s: float = 8.0  # how long a plan waits for announced frames (< the client's 10 s)
    max_robots: int = 16  # maps kept; a new robot replaces one idle for robot_idle_s, never an active one
    robot_idle_s: float = 10.0
    max_pending_frames: int = 32  # frames waiting per robot (past that the oldest waiting is dropped) ...
    max_pending_bytes: int = 32 * 1024 * 1024  # ... and their bytes
    max_queued_bytes: int = 96 * 1024 * 1024  # frames waiting over every robot
    max_depth_bytes: int = 16 * 1024 * 1024  # a larger depth payload is refused from its length
    max_events: int = 1024  # beliefs and plan queries waiting (past that refused, counted)
    status_period_s: float = 1.0
    startup_wait_s: float = 3.0  # wait this long for the estimator's token before announcing ours
    estimator_silence_s: float = 3.0  # a token with nothing else from the estimator this long: lost
    pose_wait_s: float = 1.0  # how long a target waits for the estimator to confirm a published pose
    state_dir: str | None = None  # durable maps (bridge.nodes.planner_checkpoints); None: off
    checkpoint_frames: int = 10  # a robot's map is checkpointed every this many fused frames ...
    checkpoint_s: float = 5.0  # ... or this many seconds, whichever comes first

    def __post_init__(self) -> None:
        from bridge.errors import SettingsError
        from bridge.wire.keys import check_id

        if self.target_id is not None:
            check_id(self.target_id, "planner_node.target_id", allow_wildcard=False)
        if self.maps not in ("robot", "target"):
            raise SettingsError(f"maps: expected 'robot' or 'target', got {self.maps!r}")
        if self.maps == "target" and self.state_dir is not None:
            # a checkpoint is one robot's map; a shared map would be restored over by every robot's
            raise SettingsError("maps = 'target' does not support state_dir (durable maps are per robot)")
        sep = self.joint_separation_m
        if isinstance(sep, bool) or not isinstance(sep, int | float) or not (math.isfinite(sep) and sep >= 0):
            raise SettingsError(f"joint_separation_m: expected a finite number >= 0, got {sep!r}")
        for name in (
            "belief_query_timeout_s",
            "belief_retry_s",
            "frame_wait_s",
            "plan_frames_wait_s",
            "status_period_s",
            "startup_wait_s",
            "estimator_silence_s",
            "robot_idle_s",
            "pose_wait_s",
            "checkpoint_s",
            "joint_wait_s",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise SettingsError(f"{name}: expected a number > 0, got {value!r}")
        for name in (
            "max_robots",
            "max_pending_frames",
            "max_pending_bytes",
            "max_queued_bytes",
            "max_depth_bytes",
            "max_events",
            "checkpoint_frames",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SettingsError(f"{name}: expected an integer >= 1, got {value!r}")
