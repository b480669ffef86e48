"""Registration scored against the simulator's truth: where the map frame really is.

The map frame was fixed by the first fused frame, at the pose it was fused at, so with the true
object pose at that moment the anchor is known exactly: ``A = T_world_obj(t0)^-1 T_world_map(t0)``,
and at any later time the true map pose is ``T_world_obj(t) A``. Every registration (accepted or
refused) can then be called correct or wrong, which is what a gate has to be judged by: a wrong
accepted fit puts a second, shifted copy of the surface into the map.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mapping.geometry import invert_T, wrap_angle, yaw_of

#: A registration within both of these of the true map pose counts as correct.
CORRECT_M = 0.02
CORRECT_DEG = 2.0

#: Refusals that never produced a fitted pose (nothing to score).
_UNFITTED = ("no_surface", "too_few_points")


class MapTruth:
    """The true map pose of one episode, learnt from its first fused frame."""

    def __init__(self) -> None:
        self.anchor: np.ndarray | None = None

    def score(self, outcome: Any, T_world_obj_true: np.ndarray) -> dict[str, Any] | None:
        """``{"position_m", "yaw_deg", "correct"}`` of this frame's registration against the true map
        pose, or None (no registration, nothing fitted, or the frame that anchors the map)."""
        if outcome is None or outcome.registration is None:
            return None
        if self.anchor is None:
            if outcome.fused:
                self.anchor = invert_T(T_world_obj_true) @ np.asarray(outcome.T_world_map, dtype=float)
            return None
        reg = outcome.registration
        if reg.reason in _UNFITTED:
            return None
        true_map = T_world_obj_true @ self.anchor
        pos = math.hypot(float(reg.pose[0] - true_map[0, 3]), float(reg.pose[1] - true_map[1, 3]))
        true_yaw = yaw_of(true_map)
        yaw = abs(math.degrees(float(wrap_angle(float(reg.pose[2]) - true_yaw))))
        return {"position_m": pos, "yaw_deg": yaw, "correct": pos < CORRECT_M and yaw < CORRECT_DEG}


def outcome_counts(iterations: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """Accepted / refused registrations of one episode split by correct / wrong against the truth."""
    counts = {"accepted_correct": 0, "accepted_wrong": 0, "refused_correct": 0, "refused_wrong": 0}
    for it in iterations:
        check = it.get("registration_truth")
        if not check:
            continue
        accepted = bool((it.get("registration") or {}).get("accepted"))
        key = ("accepted_" if accepted else "refused_") + ("correct" if check["correct"] else "wrong")
        counts[key] += 1
    return counts
