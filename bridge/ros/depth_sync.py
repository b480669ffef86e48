"""Depth triples by stamp: ``Image`` + ``CameraInfo`` + the camera's ``PoseStamped`` -> one ``DepthFrame``.

The three parts of a frame arrive on three topics, in any order, possibly lost (best-effort). A part is
kept until its partners arrive: partners match when their stamps are within ``tolerance_s`` of the
image's (0: equal, which is what a camera driver stamping image and info together gives). A part more
than ``window_s`` behind the newest stamp seen for that robot can no longer be matched: it is dropped and
counted (``depth.unmatched``), as is a triple whose parts disagree (size, bad values). No rclpy here: the
parts are CDR bytes, decoded by ``bridge.wire.ros_sensors``.
"""

from __future__ import annotations

import logging
from collections import Counter
from typing import Any

from bridge.errors import CodecError
from bridge.wire import ros_sensors as sensors
from mapping.frame import DepthFrame

log = logging.getLogger(__name__)

PARTS = ("image", "camera_info", "camera_pose")
_MAX_KEPT = 64  # parts kept per robot and kind, whatever the window


def _decode(part: str, payload: bytes) -> tuple[float, Any]:
    if part == "image":
        t, depth, _ = sensors.decode_depth_image(payload)
        return t, depth
    if part == "camera_info":
        t, K, hw, _ = sensors.decode_camera_info(payload)
        return t, (K, hw)
    t, T, _ = sensors.decode_pose_stamped(payload)
    return t, T


class DepthSync:
    """Joins depth parts of several robots; ``add`` returns a frame when a triple is complete."""

    def __init__(self, tolerance_s: float = 0.0, window_s: float = 1.0, counters: Counter[str] | None = None):
        self.tolerance_s = float(tolerance_s)
        self.window_s = float(window_s)
        self.counters: Counter[str] = counters if counters is not None else Counter()
        self._parts: dict[str, dict[str, list[tuple[float, Any]]]] = {}
        self._newest: dict[str, float] = {}
        self._seq: Counter[str] = Counter()

    def add(self, robot_id: str, part: str, payload: bytes) -> DepthFrame | None:
        """One part (CDR); a bad one raises ``CodecError`` (the caller counts and logs it)."""
        if part not in PARTS:
            raise CodecError("bad_key", f"depth part {part!r} is not one of {list(PARTS)}")
        t, value = _decode(part, payload)
        kept = self._parts.setdefault(robot_id, {p: [] for p in PARTS})
        kept[part].append((t, value))
        del kept[part][:-_MAX_KEPT]
        self._newest[robot_id] = max(t, self._newest.get(robot_id, t))
        frame = self._match(robot_id, kept)
        self._expire(robot_id, kept)
        return frame

    def _match(self, robot_id: str, kept: dict[str, list[tuple[float, Any]]]) -> DepthFrame | None:
        for i, (t_img, depth) in enumerate(kept["image"]):
            others = []
            for part in PARTS[1:]:
                near = [j for j, (t, _) in enumerate(kept[part]) if abs(t - t_img) <= self.tolerance_s]
                if not near:
                    break
                others.append(min(near, key=lambda j, p=part: abs(kept[p][j][0] - t_img)))  # type: ignore[misc]
            else:
                j_info, j_pose = others
                (K, hw), T = kept["camera_info"][j_info][1], kept["camera_pose"][j_pose][1]
                del kept["image"][i], kept["camera_info"][j_info], kept["camera_pose"][j_pose]
                if tuple(depth.shape) != tuple(hw):
                    raise CodecError("bad_shape", f"image {depth.shape} does not match camera info {hw}")
                seq = self._seq[robot_id]
                self._seq[robot_id] += 1
                return DepthFrame(t_s=t_img, depth_m=depth, K=K, T_world_cam=T, seq=seq)
        return None

    def _expire(self, robot_id: str, kept: dict[str, list[tuple[float, Any]]]) -> None:
        horizon = self._newest[robot_id] - self.window_s
        for part in PARTS:
            stale = [e for e in kept[part] if e[0] < horizon]
            if stale:
                kept[part][:] = [e for e in kept[part] if e[0] >= horizon]
                self.counters["depth.unmatched"] += len(stale)
                log.warning(
                    "ros node: %d %s part(s) of robot %s matched no partner within %.3f s; dropped",
                    len(stale),
                    part,
                    robot_id,
                    self.tolerance_s,
                )
