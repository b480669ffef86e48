"""Per-frame fusion outcomes on ``{prefix}/v1/robot/{id}/fusion`` (planner -> the frame's sender).

JSON (``application/json``), one message per depth frame the planner handled, published once the outcome
is final (after the estimator confirmed the frame's registration, or ``pose_wait_s`` ran out)::

    {"v": 1, "kind": "fusion_outcome", "robot_id", "seq", "t", "source",
     "fused": bool, "map_pose": [x, y, yaw] | null, "T_world_map": 4x4 | null,
     "stats": {newly_occupied, newly_free, points_used, points_total, voxels_hit,
               voxels_seen_through} | null,
     "registration": {accepted, reason, pose [3], cov 3x3, fitness, inlier_rmse_m, iterations, time_ms,
                      n_source, n_target, mahalanobis, conditioning} | null,
     "pose_status": "none" | "confirmed" | "unconfirmed", "pose_seq": int | null,
     "dropped": null | reason}

``seq`` and ``t`` are the depth frame's. ``T_world_map`` is the pose the frame was fused at (exact: a
yaw taken back through ``atan2`` would not rebuild the same rotation bits); ``map_pose`` is the same
pose as ``[x, y, atan2 yaw]`` for readers and must agree with it. ``fused`` is false when the planner
left a refused frame out of the map (``stats`` null). Registration floats that are not finite travel as
the strings ``"nan"``, ``"inf"``, ``"-inf"``; every float round-trips bit-exactly. ``pose_status``: no
pose was published for this frame (``none``), the estimator's belief named it (``confirmed``), or none
did within the wait (``unconfirmed``: the estimator refused it, or did not get it; it does not report
refusals per pose). ``dropped`` names why a frame was not handled (``no_belief``, ``fuse_failed``); the
pose fields are then null.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Literal

import numpy as np

from bridge.errors import CodecError
from bridge.wire.fields import (
    MAX_ABS_COORD_M,
    MAX_ABS_TIME_S,
    MAX_JSON_BYTES,
    WIRE_VERSION,
    as_bool,
    as_float,
    as_float_array,
    as_int,
    as_str,
    check_keys,
    check_kind,
    check_version,
    dump_json,
    float_or_special,
    load_json_object,
    parse_float_or_special,
)
from bridge.wire.keys import check_id
from mapping.geometry import yaw_of
from mapping.registration import RegistrationResult
from mapping.voxel_map import IntegrateStats
from planner.map_frame import FusionOutcome

FUSION_ENCODING = "application/json"
PoseStatus = Literal["none", "confirmed", "unconfirmed"]
POSE_STATUSES = ("none", "confirmed", "unconfirmed")
_STATS = tuple(f.name for f in fields(IntegrateStats))
_REG_FLOATS = ("fitness", "inlier_rmse_m", "time_ms", "mahalanobis", "conditioning")
_REG_INTS = ("iterations", "n_source", "n_target")
_REG_KEYS = {"accepted", "reason", "pose", "cov", *_REG_FLOATS, *_REG_INTS}
_MAX_COUNT = 2**40


@dataclass(frozen=True)
class FusionMsg:
    """One frame's fusion outcome as it travels (fields as in the module docstring)."""

    robot_id: str
    seq: int
    t: float
    T_world_map: np.ndarray | None
    stats: IntegrateStats | None = None
    registration: RegistrationResult | None = None
    pose_status: PoseStatus = "none"
    pose_seq: int | None = None
    dropped: str | None = None
    source: str = ""

    @property
    def fused(self) -> bool:
        return self.stats is not None

    def map_pose(self) -> list[float] | None:
        """``[x, y, yaw]`` of ``T_world_map`` (yaw by ``atan2``, as ``FusionOutcome.to_record``)."""
        T = self.T_world_map
        if T is None:
            return None
        return [float(T[0, 3]), float(T[1, 3]), yaw_of(T)]

    def outcome(self) -> FusionOutcome | None:
        """The ``FusionOutcome`` this message carries; None for a dropped frame."""
        if self.T_world_map is None:
            return None
        return FusionOutcome(
            stats=self.stats, T_world_map=self.T_world_map.copy(), registration=self.registration
        )


def fusion_msg(
    robot_id: str,
    seq: int,
    t_s: float,
    outcome: FusionOutcome,
    pose_status: PoseStatus = "none",
    pose_seq: int | None = None,
    source: str = "",
) -> FusionMsg:
    """The message of a fused (or deliberately not fused) frame."""
    T = np.array(outcome.T_world_map, dtype=float)
    return FusionMsg(
        robot_id,
        int(seq),
        float(t_s),
        T,
        outcome.stats,
        outcome.registration,
        pose_status,
        pose_seq,
        None,
        source,
    )


def dropped_msg(robot_id: str, seq: int, t_s: float, reason: str, source: str = "") -> FusionMsg:
    """The message of a frame the planner could not handle (``reason``)."""
    return FusionMsg(robot_id, int(seq), float(t_s), None, dropped=reason, source=source)


def _registration_obj(reg: RegistrationResult) -> dict[str, Any]:
    pose = np.asarray(reg.pose, dtype=float)
    cov = np.asarray(reg.cov, dtype=float)
    if pose.shape != (3,) or cov.shape != (3, 3):
        raise CodecError("bad_shape", f"registration pose/cov shapes {pose.shape}/{cov.shape}")
    obj: dict[str, Any] = {
        "accepted": reg.accepted,
        "reason": reg.reason or None,
        "pose": [float_or_special(v) for v in pose],
        "cov": [[float_or_special(v) for v in row] for row in cov],
    }
    for name in _REG_FLOATS:
        obj[name] = float_or_special(getattr(reg, name))
    for name in _REG_INTS:
        obj[name] = as_int(int(getattr(reg, name)), f"registration.{name}", hi=_MAX_COUNT)
    return obj


def _special_list(value: Any, n: int, name: str) -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise CodecError("bad_shape", f"{name} must be a list of {n}")
    return [parse_float_or_special(v, f"{name}[{i}]") for i, v in enumerate(value)]


def _registration(obj: Any) -> RegistrationResult:
    if not isinstance(obj, dict):
        raise CodecError("bad_type", "registration must be an object or null")
    check_keys(obj, _REG_KEYS, set(), "registration")
    accepted = as_bool(obj["accepted"], "registration.accepted")
    reason = obj["reason"]
    if reason is not None:
        reason = as_str(reason, "registration.reason", 64)
    if accepted != (not reason):
        raise CodecError("bad_value", "registration.accepted must be true exactly when reason is null")
    cov_rows = obj["cov"]
    if not isinstance(cov_rows, list) or len(cov_rows) != 3:
        raise CodecError("bad_shape", "registration.cov must be a 3x3 list")
    cov = np.array([_special_list(r, 3, f"registration.cov[{i}]") for i, r in enumerate(cov_rows)])
    kw: dict[str, Any] = {n: parse_float_or_special(obj[n], f"registration.{n}") for n in _REG_FLOATS}
    kw.update({n: as_int(obj[n], f"registration.{n}", hi=_MAX_COUNT) for n in _REG_INTS})
    pose = np.array(_special_list(obj["pose"], 3, "registration.pose"))
    return RegistrationResult(pose=pose, cov=cov, reason=reason or "", **kw)


def _stats(obj: Any) -> IntegrateStats:
    if not isinstance(obj, dict):
        raise CodecError("bad_type", "stats must be an object or null")
    check_keys(obj, set(_STATS), set(), "stats")
    return IntegrateStats(**{n: as_int(obj[n], f"stats.{n}", hi=_MAX_COUNT) for n in _STATS})


def _T(value: Any) -> np.ndarray:
    T = as_float_array(value, (4, 4), "T_world_map", MAX_ABS_COORD_M)
    R = T[:3, :3]
    if not np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9):
        raise CodecError("bad_value", "T_world_map is not a rigid transform")
    return T


def _check(msg: FusionMsg) -> FusionMsg:
    """Validate a message (the encoder and the decoder both go through here)."""
    check_id(msg.robot_id, "robot_id", allow_wildcard=False)
    as_int(msg.seq, "seq", lo=-(2**63), hi=2**63 - 1)
    as_float(msg.t, "t", MAX_ABS_TIME_S)
    if msg.pose_status not in POSE_STATUSES:
        got = f"{msg.pose_status!r:.40}"
        raise CodecError("bad_value", f"pose_status must be one of {POSE_STATUSES}, got {got}")
    if msg.pose_seq is not None:
        as_int(msg.pose_seq, "pose_seq")
    if (msg.pose_seq is None) != (msg.pose_status == "none"):
        raise CodecError("bad_value", "pose_seq is set exactly when a pose was published")
    as_str(msg.source, "source", 128)
    if msg.dropped is not None:
        if not as_str(msg.dropped, "dropped", 64):
            raise CodecError("bad_value", "dropped must name a reason")
        if msg.T_world_map is not None or msg.stats is not None or msg.registration is not None:
            raise CodecError("bad_value", "a dropped frame has no pose, stats or registration")
        if msg.pose_status != "none":
            raise CodecError("bad_value", "a dropped frame has no pose")
    elif msg.T_world_map is None:
        raise CodecError("bad_value", "T_world_map is null but the frame was not dropped")
    return msg


def encode_fusion(msg: FusionMsg) -> bytes:
    """JSON of one fusion outcome (see the module docstring)."""
    m = _check(msg)
    T = None if m.T_world_map is None else np.asarray(m.T_world_map, dtype=float)
    if T is not None:
        _T(T.tolist())  # the same rigidity and range check the decoder applies
    obj: dict[str, Any] = {
        "v": WIRE_VERSION,
        "kind": "fusion_outcome",
        "robot_id": m.robot_id,
        "seq": int(m.seq),
        "t": float(m.t),
        "source": m.source,
        "fused": m.fused,
        "map_pose": None if T is None else FusionMsg(m.robot_id, m.seq, m.t, T).map_pose(),
        "T_world_map": None if T is None else T.tolist(),
        "stats": None if m.stats is None else {n: int(getattr(m.stats, n)) for n in _STATS},
        "registration": None if m.registration is None else _registration_obj(m.registration),
        "pose_status": m.pose_status,
        "pose_seq": m.pose_seq,
        "dropped": m.dropped,
    }
    return dump_json(obj)


_KEYS = {
    "v",
    "kind",
    "robot_id",
    "seq",
    "t",
    "source",
    "fused",
    "map_pose",
    "T_world_map",
    "stats",
    "registration",
    "pose_status",
    "pose_seq",
    "dropped",
}


def decode_fusion(payload: Any, *, max_bytes: int = MAX_JSON_BYTES) -> FusionMsg:
    """A ``FusionMsg`` from its JSON; every failure is a ``CodecError`` with a reason."""
    obj = load_json_object(payload, max_bytes)
    check_version(obj, "fusion outcome")
    check_keys(obj, _KEYS - {"v"}, {"v"}, "fusion outcome")
    check_kind(obj, "fusion_outcome")
    robot_id = as_str(obj["robot_id"], "robot_id", 128)
    T = None if obj["T_world_map"] is None else _T(obj["T_world_map"])
    stats = None if obj["stats"] is None else _stats(obj["stats"])
    fused = as_bool(obj["fused"], "fused")
    if fused != (stats is not None):
        raise CodecError("bad_value", "fused must be true exactly when stats are given")
    reg = None if obj["registration"] is None else _registration(obj["registration"])
    pose_seq = obj["pose_seq"]
    dropped = obj["dropped"]
    msg = _check(
        FusionMsg(
            robot_id=robot_id,
            seq=as_int(obj["seq"], "seq", lo=-(2**63), hi=2**63 - 1),
            t=as_float(obj["t"], "t", MAX_ABS_TIME_S),
            T_world_map=T,
            stats=stats,
            registration=reg,
            pose_status=as_str(obj["pose_status"], "pose_status", 16),  # type: ignore[arg-type]
            pose_seq=None if pose_seq is None else as_int(pose_seq, "pose_seq"),
            dropped=None if dropped is None else as_str(dropped, "dropped", 64),
            source=as_str(obj["source"], "source", 128),
        )
    )
    map_pose = obj["map_pose"]
    if (map_pose is None) != (T is None):
        raise CodecError("bad_value", "map_pose and T_world_map must both be given or both be null")
    if map_pose is not None and as_float_array(map_pose, (3,), "map_pose", MAX_ABS_COORD_M).tolist() != (
        msg.map_pose()
    ):
        raise CodecError("bad_value", "map_pose does not match T_world_map")
    return msg
