"""Map-pose measurements on ``{prefix}/v1/target/{id}/pose`` (planner registration -> estimator).

JSON (``application/json``): ``{"v": 1, "t", "x", "y", "yaw", "cov": [xx, xy, xθ, yy, yθ, θθ], "source",
"seq"}`` (``v``, ``source``, ``seq`` and ``"frame"``, default ``"world"``, optional): the world pose of
the map frame at source time ``t`` (s, m, rad) and the 6 unique entries of its 3x3 covariance (m², m·rad,
rad²), which must be positive definite. ``source`` names the producer (e.g. the robot whose frame was
registered). Floats round-trip bit-exactly.

ROS 2 CDR (``application/cdr;geometry_msgs/msg/PoseWithCovarianceStamped``): stamp -> t, position x/y,
a planar orientation (a rotation about z only; roll and pitch over ``MAX_TILT_RAD`` are refused) -> yaw,
the (x, y, yaw) rows and columns of the 6x6 covariance; z, roll and pitch get ``UNMODELLED_VAR`` on the
way out and are ignored on the way in; a sample with no encoding (what zenoh-bridge-ros2dds puts) is
taken as CDR when its encapsulation header says so. The time is quantized to 1 ns and the yaw goes through a
quaternion (exact to ~1e-16 rad); CDR carries no source or seq.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bridge.errors import CodecError
from bridge.wire import ros
from bridge.wire.fields import (
    MAX_ABS_COORD_M,
    MAX_ABS_TIME_S,
    MAX_JSON_BYTES,
    WIRE_VERSION,
    as_bytes,
    as_float,
    as_float_array,
    as_int,
    as_str,
    check_keys,
    check_version,
    dump_json,
    load_json_object,
    resolve_encoding,
)

POSE_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE_JSON_ENCODING = "application/json"
POSE_CDR_ENCODING = f"application/cdr;{POSE_STAMPED}"
MAX_ABS_YAW_RAD = 1e6
MAX_TILT_RAD = 1e-3
_COV_INDEX = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_ROS_AXES = (0, 1, 5)  # x, y, yaw in ROS's (x, y, z, roll, pitch, yaw)


@dataclass(frozen=True)
class PoseMsg:
    """A map-pose measurement; ``cov`` = ``(xx, xy, xθ, yy, yθ, θθ)``."""

    t: float
    x: float
    y: float
    yaw: float
    cov: tuple[float, float, float, float, float, float]
    source: str = ""
    seq: int | None = None
    frame: str = "world"

    def cov_matrix(self) -> np.ndarray:
        """``cov`` as a symmetric (3, 3) array."""
        c = np.zeros((3, 3))
        for (i, j), v in zip(_COV_INDEX, self.cov, strict=True):
            c[i, j] = c[j, i] = v
        return c

    def pose(self) -> np.ndarray:
        """``(x, y, yaw)`` (3,)."""
        return np.array([self.x, self.y, self.yaw])


def cov_entries(cov3: Any) -> tuple[float, float, float, float, float, float]:
    """The 6 unique entries of a (3, 3) covariance, off-diagonals averaged (what the smoother uses after
    symmetrizing, so a message carries exactly the matrix the in-process call would)."""
    c = np.asarray(cov3, dtype=float)
    if c.shape != (3, 3):
        raise CodecError("bad_shape", f"pose cov must have shape (3, 3), got {c.shape}")
    s = 0.5 * (c + c.T)
    return tuple(float(s[i, j]) for i, j in _COV_INDEX)  # type: ignore[return-value]


def _pose_fields(msg: PoseMsg) -> PoseMsg:
    """Validate a message (both encoders and both decoders go through here)."""
    t = as_float(msg.t, "t", MAX_ABS_TIME_S)
    x = as_float(msg.x, "x", MAX_ABS_COORD_M)
    y = as_float(msg.y, "y", MAX_ABS_COORD_M)
    yaw = as_float(msg.yaw, "yaw", MAX_ABS_YAW_RAD)
    entries = list(msg.cov) if isinstance(msg.cov, tuple) else msg.cov
    cov = tuple(float(v) for v in as_float_array(entries, (6,), "cov", MAX_ABS_COORD_M))
    checked = PoseMsg(t, x, y, yaw, cov, "", None)  # type: ignore[arg-type]
    try:
        ok = bool(np.all(np.diag(np.linalg.cholesky(checked.cov_matrix())) > 0.0))
    except np.linalg.LinAlgError:
        ok = False
    if not ok:
        raise CodecError("bad_value", f"pose cov {list(cov)!r:.120} is not positive definite")
    source = as_str(msg.source, "source", 128)
    seq = None if msg.seq is None else as_int(msg.seq, "seq")
    frame = as_str(msg.frame, "frame", 128)
    if not frame:
        raise CodecError("bad_value", "frame must not be empty")
    return PoseMsg(t, x, y, yaw, checked.cov, source, seq, frame)


def encode_pose(msg: PoseMsg) -> bytes:
    """JSON ``{"v", "t", "x", "y", "yaw", "cov", "source"}`` plus ``"seq"`` when set and ``"frame"``."""
    m = _pose_fields(msg)
    obj: dict[str, Any] = {
        "v": WIRE_VERSION, "t": m.t, "x": m.x, "y": m.y, "yaw": m.yaw, "cov": list(m.cov), "source": m.source,
    }
    if m.seq is not None:
        obj["seq"] = m.seq
    obj["frame"] = m.frame
    return dump_json(obj)


def encode_pose_cdr(msg: PoseMsg) -> bytes:
    """ROS 2 CDR ``geometry_msgs/msg/PoseWithCovarianceStamped`` (layout in the module docstring)."""
    m = _pose_fields(msg)
    ts = ros.typestore()
    T = ts.types
    cov6 = np.diag([0.0, 0.0, ros.UNMODELLED_VAR, ros.UNMODELLED_VAR, ros.UNMODELLED_VAR, 0.0])
    c3 = m.cov_matrix()
    for a, i in enumerate(_ROS_AXES):
        for b, j in enumerate(_ROS_AXES):
            cov6[i, j] = c3[a, b]
    out = T[POSE_STAMPED](
        header=ros._header(m.t, m.frame),
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=m.x, y=m.y, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(m.yaw / 2), w=math.cos(m.yaw / 2)
                ),
            ),
            covariance=cov6.reshape(36),
        ),
    )
    return bytes(ts.serialize_cdr(out, POSE_STAMPED))


def _decode_cdr(data: bytes) -> PoseMsg:
    msg = ros._deserialize(data, POSE_STAMPED)
    t = ros.seconds_from_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec)
    q = msg.pose.pose.orientation
    qx, qy, qz, qw = (float(v) for v in (q.x, q.y, q.z, q.w))
    if not all(math.isfinite(v) for v in (qx, qy, qz, qw)):
        raise CodecError("non_finite", "orientation is not finite")
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not 0.5 < norm < 2.0:
        raise CodecError("bad_value", f"orientation quaternion has norm {norm!r:.20}, not about 1")
    # sin(tilt / 2) = |(qx, qy)| for the rotation's axis away from z
    if math.hypot(qx, qy) / norm > math.sin(MAX_TILT_RAD / 2):
        raise CodecError("bad_value", "orientation is not a rotation about z (the pose must be planar)")
    cov6 = np.asarray(msg.pose.covariance, dtype=float).reshape(6, 6)
    cov = tuple(float(cov6[_ROS_AXES[i], _ROS_AXES[j]]) for i, j in _COV_INDEX)
    z = float(msg.pose.pose.position.z)
    if not math.isfinite(z):
        raise CodecError("non_finite", "z is not finite")
    return _pose_fields(PoseMsg(
        t=t, x=float(msg.pose.pose.position.x), y=float(msg.pose.pose.position.y),
        yaw=2.0 * math.atan2(qz, qw), cov=cov, frame=str(msg.header.frame_id) or "world",  # type: ignore[arg-type]
    ))


def decode_pose(payload: Any, encoding: str, *, max_bytes: int = MAX_JSON_BYTES) -> PoseMsg:
    """A ``PoseMsg`` from JSON (``application/json``) or CDR (``application/cdr...``) by ``encoding``."""
    enc = resolve_encoding(payload, encoding, POSE_CDR_ENCODING, "pose")
    if enc.startswith("application/cdr"):
        return _decode_cdr(as_bytes(payload, max_bytes))
    if enc.split(";")[0] not in ("application/json", "text/json"):
        raise CodecError(
            "bad_encoding", f"pose encoding {enc!r:.60} is neither application/json nor application/cdr"
        )
    obj = load_json_object(payload, max_bytes)
    check_version(obj, "pose", required=False)
    check_keys(obj, {"t", "x", "y", "yaw", "cov"}, {"v", "source", "seq", "frame"}, "pose")
    return _pose_fields(PoseMsg(
        t=obj["t"], x=obj["x"], y=obj["y"], yaw=obj["yaw"], cov=obj["cov"], source=obj.get("source", ""),
        seq=obj.get("seq"), frame=obj.get("frame", "world"),
    ))
