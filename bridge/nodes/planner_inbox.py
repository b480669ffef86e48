"""Bounded intake of the planner service: depth frames per robot, and the bound on other inputs.

Zenoh callbacks hand frames to ``FrameInbox.offer`` (any thread); the node's loop takes them one at a
time per robot. What is held is bounded three ways, so a flood costs neither memory nor other robots'
latency:

- a payload over ``max_bytes`` is refused from its length, before anything is copied;
- per robot at most ``per_robot`` frames and ``per_robot_bytes`` bytes wait; past that the oldest
  waiting frame is dropped (``depth.dropped_stale``): the latest frames win;
- over every robot at most ``total_bytes`` wait; past that the robot holding the most bytes loses its
  oldest frame;
- at most ``max_robots`` robots are known (each is a map in the node); a new robot id takes the place
  of the least recently active robot idle for ``idle_s`` (no frame waiting, nothing sent or planned
  since), never of an active one: while every robot is active, a new robot's frames are refused
  (``depth.rejected.too_many_robots``). The loop learns of evicted robots from ``pop_evicted``.

Frames are numbered per robot in arrival order (1, 2, ...). A plan query announcing ``frames=<n>``
protects frames 1..n (``protect``): while a frame past every announced plan is waiting, that one is
dropped first, so a plan normally sees every frame it announced. Only when every waiting frame is
announced does the bound win over the plan (the drop is then also counted as ``depth.dropped_announced``
and the plan goes ahead once the rest is handled).

Duplicates: a frame whose ``seq`` this robot id already had accepted is refused (``admit_seq``; the loop
counts it ``depth.rejected.duplicate`` and fuses nothing), with the bookkeeping of the position fixes
(``estimator.sequence``: a seq above the highest is new, one inside a gap fills it, any other seq
at or below the highest is a duplicate). The seq comes from the frame's header, so the identity is the
robot id (the key), whatever session sent it. A robot that restarts numbers its frames from 0 again;
it is not locked out, by two rules:

- a seq already accepted but taken *later* (its source time ``t`` is after every frame accepted from
  this robot) is a new frame numbered again, not a copy: the robot's numbering starts afresh
  (``depth.seq_restarted``). A copy carries the time of the frame it copies, so it stays a duplicate;
- a robot whose clock went back too is renumbered once its seq is more than ``restart_gap`` (1024)
  below the highest (the rule for fixes of a source without a zenoh id); below that it is refused
  until its seq passes the old highest.

What a restarted planner knows starts empty (so frames a client sends again after the planner's
restart are accepted), and a robot evicted for idleness is forgotten with its map.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from estimator.sequence import SeqTracker, SeqVerdict

if TYPE_CHECKING:
    from bridge.nodes.counters import Counters

log = logging.getLogger("bridge.nodes.planner")


@dataclass
class QueuedFrame:
    """A frame as it arrived (the zenoh payload, not copied yet) and its per-robot number."""

    index: int
    payload: Any
    nbytes: int
    t_rx: float = field(default_factory=time.monotonic)
    target_id: str | None = None  # the target the frame names (its attachment), if any


@dataclass
class _RobotInbox:
    frames: deque[QueuedFrame] = field(default_factory=deque)
    nbytes: int = 0
    received: int = 0  # frames numbered so far (the last index given)
    dropped: int = 0  # frames dropped by the bounds, not taken yet by the loop's bookkeeping
    protected: int = 0  # frames 1..protected are announced by a plan
    last_active: float = field(default_factory=time.monotonic)
    seqs: SeqTracker = field(default_factory=lambda: SeqTracker(max_sources=1))
    newest_t: float = float("-inf")  # source time of the newest frame accepted (admit_seq)


class FrameInbox:
    """Thread-safe bounded depth-frame queues, one per robot, served by the loop."""

    def __init__(
        self,
        counters: Counters,
        *,
        max_bytes: int,
        per_robot: int,
        per_robot_bytes: int,
        total_bytes: int,
        max_robots: int,
        idle_s: float,
    ) -> None:
        self._counters = counters
        self.max_bytes = max_bytes
        self.per_robot = per_robot
        self.per_robot_bytes = per_robot_bytes
        self.total_bytes = total_bytes
        self.max_robots = max_robots
        self.idle_s = idle_s
        self._evicted: list[str] = []
        self._lock = threading.Lock()
        self._robots: dict[str, _RobotInbox] = {}
        self._nbytes = 0
        self._drops_logged = 0

    # -- zenoh threads --------------------------------------------------------------------------------
    def offer(self, robot_id: str, payload: Any, target_id: str | None = None) -> bool:
        """Queue one frame's payload for ``robot_id``; False when refused (counted, one log line).

        ``len(payload)`` is read before anything is copied: a zenoh ``ZBytes`` knows its length."""
        nbytes = len(payload)
        if nbytes > self.max_bytes:
            self._counters.reject("too_large", prefix="depth.")
            self._log_once(f"refused a {nbytes}-byte depth payload of {robot_id!r} (limit {self.max_bytes})")
            return False
        with self._lock:
            box = self._robots.get(robot_id)
            if box is None:
                if len(self._robots) >= self.max_robots and not self._evict_an_idle_robot():
                    self._counters.reject("too_many_robots", prefix="depth.")
                    self._log_once(
                        f"refused a frame of new robot {robot_id!r}: {self.max_robots} robots, none idle "
                        f"for {self.idle_s} s"
                    )
                    return False
                box = self._robots[robot_id] = _RobotInbox()
            box.last_active = time.monotonic()
            box.received += 1
            box.frames.append(QueuedFrame(box.received, payload, nbytes, target_id=target_id))
            box.nbytes += nbytes
            self._nbytes += nbytes
            while len(box.frames) > self.per_robot or (
                box.nbytes > self.per_robot_bytes and len(box.frames) > 1
            ):
                self._drop_one(robot_id, box)
            while self._nbytes > self.total_bytes:
                rid, fullest = max(self._robots.items(), key=lambda kv: kv[1].nbytes)
                if not fullest.frames:
                    break
                self._drop_one(rid, fullest)
        return True

    def protect(self, robot_id: str, n: int) -> None:
        """A plan announced frames 1..n of ``robot_id``: drop others before those (the loop calls this
        while the plan waits, so frames that arrive after the plan are covered too)."""
        with self._lock:
            box = self._robots.get(robot_id)
            if box is not None:
                box.protected = max(box.protected, n)
                box.last_active = time.monotonic()

    def touch(self, robot_id: str) -> None:
        """``robot_id`` was just active (a frame fused, a plan waiting or answered)."""
        with self._lock:
            box = self._robots.get(robot_id)
            if box is not None:
                box.last_active = time.monotonic()

    def known(self, robot_id: str) -> bool:
        with self._lock:
            return robot_id in self._robots

    # -- the loop thread ------------------------------------------------------------------------------
    def take(self, robot_id: str) -> QueuedFrame | None:
        """The oldest waiting frame of ``robot_id`` (None when there is none)."""
        with self._lock:
            box = self._robots.get(robot_id)
            if box is None or not box.frames:
                return None
            qf = box.frames.popleft()
            box.nbytes -= qf.nbytes
            self._nbytes -= qf.nbytes
            return qf

    def admit_seq(self, robot_id: str, seq: int, t_s: float) -> SeqVerdict:
        """Record a decoded frame's ``seq`` (and source time) for ``robot_id``; ``DUPLICATE``: refuse it.

        ``RESTARTED`` when the robot's numbering started again (see the module docstring)."""
        with self._lock:
            box = self._robots.get(robot_id)
            if box is None:  # evicted since the frame was taken: its map is gone too
                return SeqVerdict.NEW
            verdict = box.seqs.observe(robot_id, seq, anonymous=True)
            if verdict is SeqVerdict.DUPLICATE:
                if not t_s > box.newest_t:
                    return verdict
                box.seqs = SeqTracker(max_sources=1)
                box.seqs.observe(robot_id, seq)
                verdict = SeqVerdict.RESTARTED
            box.newest_t = max(box.newest_t, t_s)
            return verdict

    def seq_state(self, robot_id: str) -> tuple[int, list[int], float] | None:
        """``(highest seq, holes, newest source time)`` of ``robot_id``'s frames, for a checkpoint."""
        with self._lock:
            box = self._robots.get(robot_id)
            src = None if box is None else box.seqs.export(robot_id)
            return None if box is None or src is None else (src[0], src[1], box.newest_t)

    def restore_seq_state(self, robot_id: str, highest: int, holes: list[int], newest_t: float) -> None:
        """Frames a checkpoint holds are duplicates from now on (a client sends them again)."""
        with self._lock:
            box = self._robots.get(robot_id)
            if box is not None:
                box.seqs.restore(robot_id, highest, holes)
                box.newest_t = max(box.newest_t, newest_t)

    def robots_waiting(self) -> list[str]:
        """Robots with frames waiting, in the order they first sent one."""
        with self._lock:
            return [rid for rid, box in self._robots.items() if box.frames]

    def pop_dropped(self, robot_id: str) -> int:
        """Frames of ``robot_id`` dropped since the last call (the loop counts them as handled)."""
        with self._lock:
            box = self._robots.get(robot_id)
            if box is None:
                return 0
            n, box.dropped = box.dropped, 0
            return n

    def waiting(self, robot_id: str) -> int:
        with self._lock:
            box = self._robots.get(robot_id)
            return 0 if box is None else len(box.frames)

    def received(self, robot_id: str) -> int:
        """Frames of ``robot_id`` numbered so far."""
        with self._lock:
            box = self._robots.get(robot_id)
            return 0 if box is None else box.received

    def handled_through(self, robot_id: str, held: int | None) -> int:
        """The largest n such that frames 1..n of ``robot_id`` are all handled (fused or dropped), given
        ``held``, the number of a frame the loop took but has not handled yet (None when none)."""
        with self._lock:
            box = self._robots.get(robot_id)
            if box is None:
                return 0
            firsts = [i for i in (held, box.frames[0].index if box.frames else None) if i is not None]
            return min(firsts) - 1 if firsts else box.received

    def pop_evicted(self) -> list[str]:
        """Robots evicted since the last call (the loop forgets their maps)."""
        with self._lock:
            out, self._evicted = self._evicted, []
            return out

    @property
    def nbytes(self) -> int:
        with self._lock:
            return self._nbytes

    # -- helpers (lock held) --------------------------------------------------------------------------
    def _drop_one(self, robot_id: str, box: _RobotInbox) -> None:
        victim = next((qf for qf in box.frames if qf.index > box.protected), None)
        if victim is None:
            victim = box.frames[0]
            self._counters.incr("depth.dropped_announced")
        box.frames.remove(victim)
        box.nbytes -= victim.nbytes
        self._nbytes -= victim.nbytes
        box.dropped += 1
        self._counters.incr("depth.dropped_stale")
        self._log_once(
            f"robot {robot_id} sends frames faster than they are fused; dropping the oldest waiting"
        )

    def _evict_an_idle_robot(self) -> bool:
        now = time.monotonic()
        idle = [(box.last_active, rid) for rid, box in self._robots.items() if not box.frames]
        idle = [(t, rid) for t, rid in idle if now - t >= self.idle_s]
        if not idle:
            return False
        _, rid = min(idle)
        del self._robots[rid]
        self._evicted.append(rid)
        self._counters.incr("robots_evicted")
        log.info("planner: forgot robot %s (idle for %.1f s) to make room", rid, now - min(idle)[0])
        return True

    def _log_once(self, message: str) -> None:
        # The counters count every case; the log says it a few times only (a flood must not flood logs).
        self._drops_logged += 1
        level = logging.WARNING if self._drops_logged <= 5 else logging.DEBUG
        log.log(level, "planner: %s", message)
