"""The planner's durable maps: each robot's map checkpointed to ``--state-dir``, restored at start.

A robot's map is written (``mapping.checkpoint``: versioned, checksummed, with the map config's
fingerprint; temp file + fsync + rename) every ``every_frames`` fused frames or ``every_s`` seconds,
whichever comes first, and once more when the service stops. Beside the evidence it records the frame
counts and which frame seqs the map holds. When a robot's first frame arrives after a start, its
checkpoint (``map-<robot id>.ckpt``) is read back into the fresh map; one that is torn, of another
format version or made for another map config is refused with one line (``checkpoint.rejected`` and
``checkpoint.rejected.<reason>``) and the robot starts from an empty map.

Frames after the last checkpoint are re-requested, not lost: the planner client sends a restarted
planner every frame of the episode again (``bridge.clients.planner``). The frames the checkpoint holds
are refused as duplicates (so none is fused twice); the others are fused again if the estimator can
still place them, else dropped and counted (``depth.dropped_no_belief``): the restored map differs from
an uninterrupted one by exactly those. Counters: ``checkpoint.saved``, ``checkpoint.bytes``,
``checkpoint.ms`` (total write time, encoding included), ``checkpoint.restored``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.nodes.counters import Counters

log = logging.getLogger(__name__)


@dataclass
class MapCheckpoints:
    """``state_dir`` None: off (every method is a no-op)."""

    state_dir: Path | None
    counters: Counters
    inbox: Any  # the planner's FrameInbox: which frame seqs a map holds
    every_frames: int = 10
    every_s: float = 5.0
    _since: dict[str, tuple[int, float]] = field(default_factory=dict)  # frames fused, time at last save

    def __post_init__(self) -> None:
        if self.every_frames < 1 or not self.every_s > 0:
            raise ValueError("checkpoint every_frames must be >= 1 and every_s > 0")
        if self.state_dir is not None:
            self.state_dir = Path(self.state_dir)
            self.state_dir.mkdir(parents=True, exist_ok=True)

    def _path(self, robot_id: str) -> Path:
        assert self.state_dir is not None
        return self.state_dir / f"map-{robot_id}.ckpt"

    def restore(self, robot_id: str, robot: Any) -> None:
        """Read ``robot_id``'s checkpoint, if any, into ``robot`` (a fresh ``RobotState``)."""
        from mapping.checkpoint import CheckpointError, restore_into

        if self.state_dir is None:
            return
        path = self._path(robot_id)
        self._since[robot_id] = (0, time.monotonic())
        if not path.exists():
            return
        try:
            meta = restore_into(robot.session.voxel_map, path.read_bytes())
        except (CheckpointError, OSError) as exc:
            reason = getattr(exc, "reason", "unreadable")
            self.counters.reject(reason, prefix="checkpoint.")
            log.warning(
                "planner: checkpoint %s refused (%s); robot %s starts from an empty map", path, exc, robot_id
            )
            return
        robot.frames_fused = int(meta.get("frames_fused", 0))
        robot.frames_handled = int(meta.get("frames_handled", 0))
        seqs = meta.get("seqs")
        if isinstance(seqs, list) and len(seqs) == 3:
            self.inbox.restore_seq_state(robot_id, int(seqs[0]), [int(h) for h in seqs[1]], float(seqs[2]))
        self._since[robot_id] = (robot.frames_fused, time.monotonic())
        self.counters.incr("checkpoint.restored")
        log.info(
            "planner: robot %s map restored from %s (%d frames fused)", robot_id, path, robot.frames_fused
        )

    def after_frame(self, robot_id: str, robot: Any) -> None:
        """A frame of ``robot_id`` was handled: checkpoint when ``every_frames`` or ``every_s`` is due."""
        if self.state_dir is None:
            return
        fused_then, t_then = self._since.get(robot_id, (0, time.monotonic()))
        due = (
            robot.frames_fused - fused_then >= self.every_frames or time.monotonic() - t_then >= self.every_s
        )
        if due and robot.frames_fused != fused_then:
            self.save(robot_id, robot)

    def save(self, robot_id: str, robot: Any) -> None:
        from mapping.checkpoint import encode, write_atomic

        if self.state_dir is None:
            return
        t0 = time.perf_counter()
        meta: dict[str, Any] = {
            "robot_id": robot_id,
            "frames_fused": robot.frames_fused,
            "frames_handled": robot.frames_handled,
        }
        state = self.inbox.seq_state(robot_id)
        if state is not None:  # a frame decoded but not fused yet is not in the map: a hole
            highest, holes, newest_t = state
            holes = sorted(set(holes) | {pf.frame.seq for pf in robot.pending})
            meta["seqs"] = [highest, holes, newest_t]
        data = encode(robot.session.voxel_map, meta)
        try:
            write_atomic(self._path(robot_id), data)
        except OSError as exc:
            self.counters.incr("checkpoint.write_failed")
            log.warning("planner: checkpoint of robot %s not written: %s", robot_id, exc)
            return
        self._since[robot_id] = (robot.frames_fused, time.monotonic())
        self.counters.incr("checkpoint.saved")
        self.counters.incr("checkpoint.bytes", len(data))
        self.counters.incr("checkpoint.ms", round(1000 * (time.perf_counter() - t0)))

    def save_all(self, robots: dict[str, Any]) -> None:
        """At shutdown: every robot whose map changed since its last checkpoint."""
        for robot_id, robot in robots.items():
            if robot.frames_fused != self._since.get(robot_id, (-1, 0.0))[0]:
                self.save(robot_id, robot)
