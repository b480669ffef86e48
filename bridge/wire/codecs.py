"""Versioned wire codecs of the v1 contract (docs/wire.md): pure ``encode_*`` / ``decode_*`` pairs.

Every decoder validates strictly and raises only ``CodecError`` (with a ``reason`` slug); floats
round-trip bit-exactly (JSON via repr floats, binary via little-endian float64). Size limits are keyword
arguments with the module defaults below. Plan request/reply codecs live in ``bridge.wire.plans`` and
are re-exported here; ROS 2 CDR is in ``bridge.wire.ros``.

Payloads (every JSON object carries ``"v": 1``; unknown fields are rejected):

- position, ``application/json``: ``{"t", "x", "y"}`` + optional ``"sigma"`` (m, > 0), ``"cov"``
  (``[xx, xy, yy]``, m^2, a positive definite 2x2 measurement covariance that overrides sigma),
  ``"seq"`` (int >= 0), ``"frame"`` (default ``"world"``); ``"v"`` may be omitted by third-party sources.
  ``application/cdr;geometry_msgs/msg/PointStamped``: ROS 2 CDR (stamp -> t, point.x/y, header.frame_id;
  it has no covariance); with no encoding (``zenoh/bytes``, what zenoh-bridge-ros2dds puts) the CDR header.
- belief: ``{"v", "kind": "belief_msg", "target_id", "seq", "backend", "current", "predicted"}`` +
  optional ``"measurement": {"kind": "position" | "pose", "t", "seq"}`` (what was just accepted; its
  ``t`` may precede ``current.t`` when it arrived out of order); each belief ``{"t", "mean": [4],
  "cov": [[4] x 4], "q_c", "prev_heading_rad", "min_speed_mps", "backend"}``, with pose tracking also
  ``"full_mean": [9]``, ``"full_cov": [[9] x 9]``, ``"q_yaw"``, ``"q_anchor"``, ``"q_anchor_yaw"``
  (``estimator.Belief``; docs/estimator-model.md).
- pose: see ``bridge.wire.pose``.
- belief/at reply: ``{"v", "kind": "belief", <belief fields>}``; refusals are ``reply_err`` payloads
  ``{"v", "kind": "error", "reason": "<slug>: <message>"}``.
- odom: ROS 2 CDR ``nav_msgs/msg/Odometry`` (see ``bridge.wire.ros`` for the covariance layout).
- depth: binary, little-endian: ``b"MUAD"``, u16 version, u16 0, u32 height, u32 width, i64 seq, f64 t,
  9 x f64 K, 16 x f64 T_world_cam (row-major), then height x width float32 depth (row-major).
- plan request / reply / error: JSON, see ``bridge.wire.plans``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from bridge.errors import CodecError
from bridge.wire import ros as ros_msgs
from bridge.wire.beliefs import (
    BeliefMsg,
    decode_belief,
    decode_belief_single,
    encode_belief,
    encode_belief_single,
)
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
from bridge.wire.plans import (
    MAX_PLAN_REPLY_BYTES,
    decode_error,
    decode_plan_reply,
    decode_plan_request,
    encode_error,
    encode_plan_error,
    encode_plan_reply,
    encode_plan_request,
)
from estimator.belief import Belief
from mapping.frame import DepthFrame

__all__ = [
    "MAX_DEPTH_BYTES",
    "MAX_JSON_BYTES",
    "MAX_PLAN_REPLY_BYTES",
    "POSITION_CDR_ENCODING",
    "POSITION_JSON_ENCODING",
    "WIRE_VERSION",
    "BeliefMsg",
    "PositionMsg",
    "decode_belief",
    "decode_belief_single",
    "decode_depth",
    "decode_error",
    "decode_plan_reply",
    "decode_plan_request",
    "decode_position",
    "encode_belief",
    "encode_belief_single",
    "encode_depth",
    "encode_error",
    "encode_odometry_cdr",
    "encode_plan_error",
    "encode_plan_reply",
    "encode_plan_request",
    "encode_position",
    "encode_position_cdr",
]

MAX_DEPTH_BYTES = 16 * 1024 * 1024
POSITION_JSON_ENCODING = "application/json"
POSITION_CDR_ENCODING = f"application/cdr;{ros_msgs.POINT_STAMPED}"
#: zenoh encoding strings of the other messages (publishers set them; decoders do not depend on them)
BELIEF_ENCODING = "application/json"
ODOM_ENCODING = f"application/cdr;{ros_msgs.ODOMETRY}"
DEPTH_ENCODING = "application/octet-stream;mua/depth/v1"
#: what a sample without an encoding reports; the CDR encapsulation header (big / little endian) tells


# ---------------------------------------------------------------------------------------------- position
@dataclass(frozen=True)
class PositionMsg:
    """A planar position measurement at source time ``t`` (s); ``sigma`` (m) overrides the default noise,
    ``cov`` = ``(xx, xy, yy)`` (m^2) a full 2x2 measurement covariance that overrides both."""

    t: float
    x: float
    y: float
    sigma: float | None = None
    seq: int | None = None
    frame: str = "world"
    cov: tuple[float, float, float] | None = None

    def cov_matrix(self) -> np.ndarray | None:
        """``cov`` as a symmetric (2, 2) array, or None."""
        if self.cov is None:
            return None
        xx, xy, yy = self.cov
        return np.array([[xx, xy], [xy, yy]], dtype=float)


def _position_cov(value: Any) -> tuple[float, float, float]:
    """``[xx, xy, yy]`` -> a checked tuple: finite entries and a positive definite matrix."""
    entries = list(value) if isinstance(value, tuple) else value
    xx, xy, yy = (float(v) for v in as_float_array(entries, (3,), "cov", MAX_ABS_COORD_M))
    # Sylvester: both leading minors > 0 (|entries| <= 1e9, so the products cannot overflow)
    if not (xx > 0.0 and xx * yy - xy * xy > 0.0):
        raise CodecError("bad_value", f"cov [xx, xy, yy] = {[xx, xy, yy]!r:.100} is not positive definite")
    return xx, xy, yy


def _position_fields(msg: PositionMsg) -> PositionMsg:
    """Validate a message (used by both encoders and the JSON decoder)."""
    t = as_float(msg.t, "t", MAX_ABS_TIME_S)
    x = as_float(msg.x, "x", MAX_ABS_COORD_M)
    y = as_float(msg.y, "y", MAX_ABS_COORD_M)
    sigma = None
    if msg.sigma is not None:
        sigma = as_float(msg.sigma, "sigma", MAX_ABS_COORD_M)
        if sigma <= 0.0:
            raise CodecError("bad_value", f"sigma must be positive, got {sigma!r}")
    seq = None if msg.seq is None else as_int(msg.seq, "seq")
    frame = as_str(msg.frame, "frame", 128)
    if not frame:
        raise CodecError("bad_value", "frame must not be empty")
    cov = None if msg.cov is None else _position_cov(msg.cov)
    return PositionMsg(t=t, x=x, y=y, sigma=sigma, seq=seq, frame=frame, cov=cov)


def encode_position(msg: PositionMsg) -> bytes:
    """JSON ``{"v", "t", "x", "y"}`` plus ``"sigma"``/``"cov"``/``"seq"`` when set and ``"frame"``."""
    m = _position_fields(msg)
    obj: dict[str, Any] = {"v": WIRE_VERSION, "t": m.t, "x": m.x, "y": m.y}
    if m.sigma is not None:
        obj["sigma"] = m.sigma
    if m.cov is not None:
        obj["cov"] = list(m.cov)
    if m.seq is not None:
        obj["seq"] = m.seq
    obj["frame"] = m.frame
    return dump_json(obj)


def encode_position_cdr(msg: PositionMsg) -> bytes:
    """ROS 2 CDR ``geometry_msgs/msg/PointStamped`` (no sigma, cov or seq; time quantized to 1 ns)."""
    m = _position_fields(msg)
    return ros_msgs.encode_point_stamped(m.t, m.x, m.y, m.frame)


def decode_position(payload: Any, encoding: str, *, max_bytes: int = MAX_JSON_BYTES) -> PositionMsg:
    """A ``PositionMsg`` from JSON (``application/json``) or CDR (``application/cdr...``) by ``encoding``.

    The version field ``v`` is optional in position JSON so that third-party sources can send the bare
    ``{"t", "x", "y"}``; when present it must be 1.
    """
    enc = resolve_encoding(payload, encoding, POSITION_CDR_ENCODING, "position")
    if enc.startswith("application/cdr"):
        data = as_bytes(payload, max_bytes)
        t, x, y, z, frame = ros_msgs.decode_point_stamped(data)
        if not math.isfinite(z):
            raise CodecError("non_finite", "z is not finite")
        return _position_fields(PositionMsg(t=t, x=x, y=y, frame=frame or "world"))
    if enc.split(";")[0] not in ("application/json", "text/json"):
        raise CodecError(
            "bad_encoding", f"position encoding {enc!r:.60} is neither application/json nor application/cdr"
        )
    obj = load_json_object(payload, max_bytes)
    check_version(obj, "position", required=False)
    check_keys(obj, {"t", "x", "y"}, {"v", "sigma", "cov", "seq", "frame"}, "position")
    return _position_fields(
        PositionMsg(
            t=obj["t"],
            x=obj["x"],
            y=obj["y"],
            sigma=obj.get("sigma"),
            seq=obj.get("seq"),
            frame=obj.get("frame", "world"),
            cov=obj.get("cov"),
        )
    )


def encode_odometry_cdr(b: Belief, frame_id: str = "world", child_frame_id: str = "object") -> bytes:
    """ROS 2 CDR ``nav_msgs/msg/Odometry`` mirror of a belief (layout in ``bridge.wire.ros``)."""
    return ros_msgs.encode_odometry(b, frame_id, child_frame_id)


# ---------------------------------------------------------------------------------------------- depth
# Little-endian header: magic, version u16, reserved u16, height u32, width u32, seq i64, t f64,
# K 9 x f64 (row-major), T_world_cam 16 x f64 (row-major); then height*width float32 depth (row-major).
_DEPTH_MAGIC = b"MUAD"
_DEPTH_HEADER = struct.Struct("<4sHHIIqd9d16d")
MAX_DEPTH_SIDE = 8192
#: focal lengths (px) a pinhole camera can have: below 1 px or past 1e5 px (a 2 degree view at 8192 px)
#: a K is a corrupted one, which would spread a frame's rays over the whole map
FOCAL_RANGE_PX = (1.0, 1e5)


def encode_depth(frame: DepthFrame) -> bytes:
    """Compact binary depth frame (header + float32 depth); ``depth_m`` is stored as float32."""
    depth = np.asarray(frame.depth_m)
    if depth.ndim != 2 or not (0 < depth.shape[0] <= MAX_DEPTH_SIDE and 0 < depth.shape[1] <= MAX_DEPTH_SIDE):
        raise CodecError(
            "bad_shape", f"depth must be (H, W) with sides in 1..{MAX_DEPTH_SIDE}, got {depth.shape}"
        )
    K = np.asarray(frame.K, dtype=float)
    T = np.asarray(frame.T_world_cam, dtype=float)
    if K.shape != (3, 3) or T.shape != (4, 4):
        raise CodecError("bad_shape", f"K must be (3, 3) and T_world_cam (4, 4), got {K.shape} and {T.shape}")
    header = _DEPTH_HEADER.pack(
        _DEPTH_MAGIC,
        WIRE_VERSION,
        0,
        depth.shape[0],
        depth.shape[1],
        as_int(int(frame.seq), "seq"),
        as_float(float(frame.t_s), "t_s", MAX_ABS_TIME_S),
        *K.reshape(9).tolist(),
        *T.reshape(16).tolist(),
    )
    return header + np.ascontiguousarray(depth, dtype="<f4").tobytes()


def decode_depth(payload: Any, *, max_bytes: int = MAX_DEPTH_BYTES) -> DepthFrame:
    """Inverse of ``encode_depth``: checks sizes, a plausible pinhole ``K`` (focal lengths within
    ``FOCAL_RANGE_PX``, |skew| <= fx, principal point inside the image) and a rigid ``T_world_cam``.

    A payload longer than ``max_bytes`` is refused from its length, before it is copied.
    Depth pixels may be 0, NaN or inf (no return) but never negative.
    """
    data = as_bytes(payload, max_bytes)
    if len(data) < _DEPTH_HEADER.size:
        raise CodecError("bad_shape", f"depth payload of {len(data)} bytes is shorter than its header")
    magic, version, _reserved, h, w, seq, t, *rest = _DEPTH_HEADER.unpack_from(data)
    if magic != _DEPTH_MAGIC:
        raise CodecError("bad_type", "not a depth frame (bad magic)")
    if version != WIRE_VERSION:
        raise CodecError(
            "bad_version", f"depth frame has wire version {version}, this node speaks {WIRE_VERSION}"
        )
    if not (0 < h <= MAX_DEPTH_SIDE and 0 < w <= MAX_DEPTH_SIDE):
        raise CodecError("bad_shape", f"depth image {h}x{w} outside 1..{MAX_DEPTH_SIDE}")
    if len(data) != _DEPTH_HEADER.size + 4 * h * w:
        raise CodecError(
            "bad_shape",
            f"depth payload is {len(data)} bytes, a {h}x{w} frame needs {_DEPTH_HEADER.size + 4 * h * w}",
        )
    if seq < 0:
        raise CodecError("out_of_range", "seq must be non-negative")
    t_s = as_float(t, "t_s", MAX_ABS_TIME_S)
    K = np.array(rest[:9], dtype=float).reshape(3, 3)
    T = np.array(rest[9:], dtype=float).reshape(4, 4)
    if not (np.all(np.isfinite(K)) and np.all(np.isfinite(T))):
        raise CodecError("non_finite", "K or T_world_cam is not finite")
    if not (np.array_equal(K[2], [0.0, 0.0, 1.0]) and K[1, 0] == 0):
        raise CodecError("bad_value", "K is not a pinhole intrinsic matrix")
    fx, skew, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    lo, hi = FOCAL_RANGE_PX
    if not (lo <= fx <= hi and lo <= fy <= hi and abs(skew) <= fx):
        raise CodecError(
            "bad_value", f"K focal lengths fx={fx:.6g}, fy={fy:.6g} (skew {skew:.6g}) not in {lo:g}..{hi:g}"
        )
    if not (0.0 <= cx <= w and 0.0 <= cy <= h):
        raise CodecError("bad_value", f"K principal point ({cx:.6g}, {cy:.6g}) outside the {w}x{h} image")
    R = T[:3, :3]
    if (
        np.max(np.abs(R)) > 1.0 + 1e-6  # a rotation's entries are within [-1, 1]; also keeps R @ R.T finite
        or np.max(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0])) > 1e-6
        or np.max(np.abs(R @ R.T - np.eye(3))) > 1e-6
        or np.linalg.det(R) < 0
        or np.max(np.abs(T[:3, 3])) > MAX_ABS_COORD_M
    ):
        raise CodecError("bad_value", "T_world_cam is not a rigid transform")
    depth = np.frombuffer(data, dtype="<f4", offset=_DEPTH_HEADER.size).reshape(h, w).astype(np.float32)
    if np.any(depth < 0.0):
        raise CodecError("bad_value", "depth has negative values")
    return DepthFrame(t_s=t_s, depth_m=depth, K=K, T_world_cam=T, seq=int(seq))
