"""ROS 2 CDR messages through the ``rosbags`` typestore (ROS 2 Humble definitions), no ROS install needed.

In: ``geometry_msgs/msg/PointStamped`` positions. Out: ``nav_msgs/msg/Odometry``, the belief mirror for
ROS 2 tools. ROS time is ``sec`` (int32) + ``nanosec`` (uint32), so a time that travels through CDR is
quantized to 1 ns; positions are float64 and exact.

Odometry as ROS defines it (nav_msgs/msg/Odometry): the pose is in ``header.frame_id`` (world), the
twist in ``child_frame_id`` (the object frame, x along the heading); each covariance is 6x6 row-major
over (x, y, z, rotation about x, y, z). Under our planar model z, roll and pitch (and their rates) are
fixed, so their variances are 0. The yaw variance is the first-order propagation of the velocity
covariance through ``atan2(vy, vx)``; below the speed threshold the heading is the kept previous one and
its variance that of a uniform angle, ``pi^2/3``. The yaw rate is not modelled (constant-velocity prior):
it gets the large variance ``UNMODELLED_VAR``.
"""

from __future__ import annotations

import functools
import math
import struct
from typing import Any

import numpy as np

from bridge.errors import CodecError
from estimator.belief import nominal_heading_variance

POINT_STAMPED = "geometry_msgs/msg/PointStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
UNMODELLED_VAR = 1e3
_INT32 = 2**31


@functools.lru_cache(maxsize=1)
def typestore() -> Any:
    """The ROS 2 Humble typestore (built once; it is immutable after construction)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def stamp_from_seconds(t_s: float) -> tuple[int, int]:
    """``(sec, nanosec)``, ``0 <= nanosec < 1e9``, nearest to ``t_s``; ``CodecError`` outside int32 sec."""
    if not math.isfinite(t_s):
        raise CodecError("non_finite", "time is not finite")
    sec = math.floor(t_s)
    nsec = round((t_s - sec) * 1e9)
    if nsec >= 1_000_000_000:
        sec, nsec = sec + 1, 0
    if not -_INT32 <= sec < _INT32:
        raise CodecError("out_of_range", f"time {t_s!r} s does not fit a ROS int32 seconds field")
    return int(sec), int(nsec)


def seconds_from_stamp(sec: int, nanosec: int) -> float:
    """Float seconds of a ROS time."""
    if not 0 <= nanosec < 1_000_000_000:
        raise CodecError("bad_value", f"ROS time nanosec {nanosec} not in [0, 1e9)")
    return sec + nanosec * 1e-9


def _header(t_s: float, frame_id: str) -> Any:
    ts = typestore()
    sec, nsec = stamp_from_seconds(t_s)
    return ts.types["std_msgs/msg/Header"](
        stamp=ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id
    )


def encode_point_stamped(
    t_s: float, x_m: float, y_m: float, frame_id: str = "world", z_m: float = 0.0
) -> bytes:
    """CDR ``geometry_msgs/msg/PointStamped``."""
    ts = typestore()
    msg = ts.types[POINT_STAMPED](
        header=_header(t_s, frame_id),
        point=ts.types["geometry_msgs/msg/Point"](x=float(x_m), y=float(y_m), z=float(z_m)),
    )
    return bytes(ts.serialize_cdr(msg, POINT_STAMPED))


def _deserialize(payload: bytes, msgtype: str) -> Any:
    ts = typestore()
    try:
        msg = ts.deserialize_cdr(payload, msgtype)
    # rosbags raises whatever its parser hits on garbage (struct.error, IndexError, UnicodeDecodeError,
    # ValueError, ...): every one of them means "not a valid message of this type".
    except Exception as exc:
        raise CodecError("bad_cdr", f"not a CDR {msgtype} ({type(exc).__name__})") from None
    return msg


def decode_point_stamped(payload: bytes) -> tuple[float, float, float, float, str]:
    """``(t_s, x_m, y_m, z_m, frame_id)`` of a CDR ``PointStamped``; ``CodecError`` if it is not one."""
    msg = _deserialize(payload, POINT_STAMPED)
    t_s = seconds_from_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec)
    return t_s, float(msg.point.x), float(msg.point.y), float(msg.point.z), str(msg.header.frame_id)


def _odometry_fields(belief: Any) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """``(yaw_rad, pose_cov (6, 6), v_obj (2,), twist_cov (6, 6))`` of a belief's Odometry mirror."""
    mean, cov = belief.mean, belief.cov
    yaw = belief.heading_rad
    var_yaw, cov_p_yaw = nominal_heading_variance(mean, cov, belief.min_speed_mps)
    pose_cov = np.zeros((6, 6))
    pose_cov[:2, :2] = cov[:2, :2]
    pose_cov[:2, 5] = pose_cov[5, :2] = cov_p_yaw
    pose_cov[5, 5] = var_yaw
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s], [s, c]])  # world <- object (planar)
    v_obj = R.T @ mean[2:]
    twist_cov = np.zeros((6, 6))
    twist_cov[:2, :2] = R.T @ cov[2:, 2:] @ R
    twist_cov[5, 5] = UNMODELLED_VAR
    return yaw, pose_cov, v_obj, twist_cov


def encode_odometry(belief: Any, frame_id: str = "world", child_frame_id: str = "object") -> bytes:
    """CDR ``nav_msgs/msg/Odometry`` mirror of a ``Belief`` (see the module docstring for the layout)."""
    mean = belief.mean
    yaw, pose_cov, v_obj, twist_cov = _odometry_fields(belief)
    sec, nsec = stamp_from_seconds(belief.t)
    return _cdr_odometry(
        sec,
        nsec,
        frame_id,
        child_frame_id,
        (float(mean[0]), float(mean[1]), 0.0, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)),
        pose_cov.reshape(36),
        (float(v_obj[0]), float(v_obj[1]), 0.0, 0.0, 0.0, 0.0),
        twist_cov.reshape(36),
    )


def _cdr_string(buf: bytearray, text: str) -> None:
    buf.extend(b"\0" * (-(len(buf) - 4) % 4))
    data = text.encode("utf-8") + b"\0"
    buf.extend(struct.pack("<I", len(data)))
    buf.extend(data)


def _cdr_odometry(
    sec: int,
    nsec: int,
    frame_id: str,
    child_frame_id: str,
    pose7: tuple[float, ...],
    pose_cov: np.ndarray,
    twist6: tuple[float, ...],
    twist_cov: np.ndarray,
) -> bytes:
    """``nav_msgs/msg/Odometry`` as little-endian CDR, packed by hand: the message layout is fixed, and
    the generic serializer cost more than the rest of an estimator update (``encode_odometry_rosbags``
    is the reference it is tested against)."""
    buf = bytearray(b"\x00\x01\x00\x00")  # CDR little-endian encapsulation; alignment counts after it
    buf.extend(struct.pack("<iI", sec, nsec))
    _cdr_string(buf, frame_id)
    _cdr_string(buf, child_frame_id)
    buf.extend(b"\0" * (-(len(buf) - 4) % 8))
    buf.extend(struct.pack("<7d", *pose7))
    buf.extend(np.ascontiguousarray(pose_cov, dtype="<f8").tobytes())
    buf.extend(struct.pack("<6d", *twist6))
    buf.extend(np.ascontiguousarray(twist_cov, dtype="<f8").tobytes())
    return bytes(buf)


def encode_odometry_rosbags(belief: Any, frame_id: str = "world", child_frame_id: str = "object") -> bytes:
    """The same message through the rosbags serializer (the reference of ``encode_odometry``)."""
    ts = typestore()
    T = ts.types
    mean = belief.mean
    yaw, pose_cov, v_obj, twist_cov = _odometry_fields(belief)
    vec3 = T["geometry_msgs/msg/Vector3"]
    msg = T[ODOMETRY](
        header=_header(belief.t, frame_id),
        child_frame_id=child_frame_id,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=float(mean[0]), y=float(mean[1]), z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
                ),
            ),
            covariance=pose_cov.reshape(36),
        ),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=vec3(x=float(v_obj[0]), y=float(v_obj[1]), z=0.0), angular=vec3(x=0.0, y=0.0, z=0.0)
            ),
            covariance=twist_cov.reshape(36),
        ),
    )
    return bytes(ts.serialize_cdr(msg, ODOMETRY))


def decode_odometry(payload: bytes) -> Any:
    """The rosbags ``nav_msgs/msg/Odometry`` object of a CDR payload (for tests and ROS-side tools)."""
    return _deserialize(bytes(payload), ODOMETRY)
