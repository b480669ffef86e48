"""ROS 2 robot I/O through the ``rosbags`` typestore: depth ``Image``, ``CameraInfo``, ``PoseStamped``,
``PointCloud2``.

- depth ``sensor_msgs/msg/Image``: ``32FC1`` (metres, NaN or 0 = no return) or ``16UC1`` (millimetres,
  0 = no return), as REP-118 defines depth images; little- or big-endian.
- ``sensor_msgs/msg/CameraInfo``: the intrinsics ``k`` (3x3 row-major) and the image size.
- ``geometry_msgs/msg/PoseStamped``: a rigid transform (the camera pose ``T_world_cam`` of the optical
  frame, or the chosen view); the quaternion must be unit to 1e-6 (it is normalised before use).
- ``sensor_msgs/msg/PointCloud2``: map voxel centres, fields x, y, z (float32) and label (uint8), 16-byte
  points, little-endian, unorganised (height 1).

Every decoder validates and raises only ``CodecError``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bridge.errors import CodecError
from bridge.wire.ros import _deserialize, _header, seconds_from_stamp, typestore
from mapping.frame import DepthFrame

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
DEPTH_ENCODINGS = ("32FC1", "16UC1")
MAX_SIDE = 8192
MAX_POINTS = 4_000_000
_MM = 1e-3
_PF_FLOAT32, _PF_UINT8 = 7, 2  # sensor_msgs/PointField datatypes


def _stamp_s(msg: Any) -> float:
    return seconds_from_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec)


# ---------------------------------------------------------------------------------------------- Image
def encode_depth_image(
    t_s: float, depth_m: np.ndarray, encoding: str = "32FC1", frame_id: str = "camera"
) -> bytes:
    """CDR depth ``Image`` of a (H, W) z-depth in metres; 16UC1 rounds to mm (no return -> 0)."""
    depth = np.asarray(depth_m, dtype=np.float64)
    if depth.ndim != 2 or not (0 < depth.shape[0] <= MAX_SIDE and 0 < depth.shape[1] <= MAX_SIDE):
        raise CodecError("bad_shape", f"depth must be (H, W) with sides in 1..{MAX_SIDE}, got {depth.shape}")
    h, w = depth.shape
    if encoding == "32FC1":
        data = np.ascontiguousarray(depth, dtype="<f4")
        step = 4 * w
    elif encoding == "16UC1":
        mm = np.where(np.isfinite(depth) & (depth > 0), np.round(depth / _MM), 0.0)
        data = np.ascontiguousarray(np.where(mm <= 65535, mm, 0), dtype="<u2")
        step = 2 * w
    else:
        raise CodecError("bad_encoding", f"depth encoding {encoding!r} is not one of {list(DEPTH_ENCODINGS)}")
    ts = typestore()
    msg = ts.types[IMAGE](
        header=_header(t_s, frame_id),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=0,
        step=step,
        data=np.frombuffer(data.tobytes(), dtype=np.uint8),
    )
    return bytes(ts.serialize_cdr(msg, IMAGE))


def decode_depth_image(payload: bytes) -> tuple[float, np.ndarray, str]:
    """``(t_s, depth_m (H, W) float32, frame_id)``; 32FC1 values as sent (NaN, inf, 0: no return)."""
    msg = _deserialize(bytes(payload), IMAGE)
    h, w, enc = int(msg.height), int(msg.width), str(msg.encoding)
    if not (0 < h <= MAX_SIDE and 0 < w <= MAX_SIDE):
        raise CodecError("bad_shape", f"image {h}x{w} outside 1..{MAX_SIDE}")
    if enc not in DEPTH_ENCODINGS:
        raise CodecError(
            "bad_encoding", f"image encoding {enc!r} is not a depth encoding {list(DEPTH_ENCODINGS)}"
        )
    size = 4 if enc == "32FC1" else 2
    step = int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if step < size * w or len(data) != step * h:
        raise CodecError("bad_shape", f"image step {step} / {len(data)} bytes do not fit {h}x{w} {enc}")
    order = ">" if msg.is_bigendian else "<"
    rows = data.reshape(h, step)[:, : size * w]
    kind = "f4" if enc == "32FC1" else "u2"
    values = np.ascontiguousarray(rows).view(order + kind).reshape(h, w)
    depth = values.astype(np.float32) * (np.float32(1.0) if enc == "32FC1" else np.float32(_MM))
    if np.any(depth < 0.0):
        raise CodecError("bad_value", "depth image has negative values")
    return _stamp_s(msg), depth, str(msg.header.frame_id)


# ---------------------------------------------------------------------------------------------- CameraInfo
def encode_camera_info(t_s: float, K: np.ndarray, width: int, height: int, frame_id: str = "camera") -> bytes:
    """CDR ``CameraInfo``: ``k`` = K, ``p`` = [K | 0], identity ``r``, no distortion (plumb_bob, zeros)."""
    K = _check_K(np.asarray(K, dtype=float))
    ts = typestore()
    T = ts.types
    P = np.zeros((3, 4))
    P[:, :3] = K
    msg = T[CAMERA_INFO](
        header=_header(t_s, frame_id),
        height=int(height),
        width=int(width),
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=K.reshape(9).copy(),
        r=np.eye(3).reshape(9),
        p=P.reshape(12),
        binning_x=0,
        binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )
    return bytes(ts.serialize_cdr(msg, CAMERA_INFO))


def _check_K(K: np.ndarray) -> np.ndarray:
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise CodecError("bad_value", "K must be a finite 3x3 matrix")
    if not (K[0, 0] > 0 and K[1, 1] > 0 and np.array_equal(K[2], [0.0, 0.0, 1.0]) and K[1, 0] == 0):
        raise CodecError("bad_value", "K is not a pinhole intrinsic matrix")
    if np.any(np.abs(K) >= 1e9):
        raise CodecError("out_of_range", "K entries out of range")
    return K


def decode_camera_info(payload: bytes) -> tuple[float, np.ndarray, tuple[int, int], str]:
    """``(t_s, K (3, 3), (height, width), frame_id)`` of a CDR ``CameraInfo``."""
    msg = _deserialize(bytes(payload), CAMERA_INFO)
    K = _check_K(np.asarray(msg.k, dtype=float).reshape(3, 3))
    h, w = int(msg.height), int(msg.width)
    if not (0 < h <= MAX_SIDE and 0 < w <= MAX_SIDE):
        raise CodecError("bad_shape", f"camera info size {h}x{w} outside 1..{MAX_SIDE}")
    return _stamp_s(msg), K, (h, w), str(msg.header.frame_id)


# ---------------------------------------------------------------------------------------------- PoseStamped
def quaternion_from_R(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion ``(x, y, z, w)`` of a rotation matrix, ``w >= 0`` (Shepperd's method)."""
    m = np.asarray(R, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-300))
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = (v[0], v[1], v[2], (m[k, j] - m[j, k]) / s)
    n = math.sqrt(sum(c * c for c in q))
    x, y, z, w = (c / n for c in q)
    return (-x, -y, -z, -w) if w < 0 else (x, y, z, w)


def R_from_quaternion(x: float, y: float, z: float, w: float) -> np.ndarray:
    """Rotation matrix of a unit quaternion."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def encode_pose_stamped(t_s: float, T: np.ndarray, frame_id: str = "world") -> bytes:
    """CDR ``PoseStamped`` of a rigid (4, 4) transform."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise CodecError("bad_value", "pose must be a finite 4x4 transform")
    x, y, z, w = quaternion_from_R(T[:3, :3])
    ts = typestore()
    Ty = ts.types
    msg = Ty[POSE_STAMPED](
        header=_header(t_s, frame_id),
        pose=Ty["geometry_msgs/msg/Pose"](
            position=Ty["geometry_msgs/msg/Point"](x=float(T[0, 3]), y=float(T[1, 3]), z=float(T[2, 3])),
            orientation=Ty["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
        ),
    )
    return bytes(ts.serialize_cdr(msg, POSE_STAMPED))


def decode_pose_stamped(payload: bytes, *, max_abs_m: float = 1e6) -> tuple[float, np.ndarray, str]:
    """``(t_s, T (4, 4), frame_id)`` of a CDR ``PoseStamped``."""
    msg = _deserialize(bytes(payload), POSE_STAMPED)
    p, o = msg.pose.position, msg.pose.orientation
    q = np.array([o.x, o.y, o.z, o.w], dtype=float)
    t = np.array([p.x, p.y, p.z], dtype=float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
        raise CodecError("non_finite", "pose is not finite")
    if np.max(np.abs(t)) > max_abs_m:
        raise CodecError("out_of_range", f"pose position beyond {max_abs_m} m")
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > 1e-6:
        raise CodecError("bad_value", f"orientation quaternion has norm {n!r}, not 1")
    T = np.eye(4)
    T[:3, :3] = R_from_quaternion(*(q / n))
    T[:3, 3] = t
    return _stamp_s(msg), T, str(msg.header.frame_id)


# ---------------------------------------------------------------------------------------------- PointCloud2
def encode_point_cloud(t_s: float, points: np.ndarray, labels: np.ndarray, frame_id: str = "object") -> bytes:
    """CDR ``PointCloud2`` of (N, 3) points (stored float32) with (N,) uint8 labels."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lab = np.asarray(labels).reshape(-1)
    if len(lab) != len(pts) or len(pts) > MAX_POINTS:
        raise CodecError("bad_shape", f"{len(pts)} points with {len(lab)} labels (at most {MAX_POINTS})")
    if not np.all(np.isfinite(pts)) or np.any((lab < 0) | (lab > 255)):
        raise CodecError("bad_value", "points must be finite and labels in 0..255")
    rec = np.zeros(len(pts), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("label", "u1"), ("_", "V3")])
    rec["x"], rec["y"], rec["z"], rec["label"] = pts[:, 0], pts[:, 1], pts[:, 2], lab
    ts = typestore()
    T = ts.types
    field = T["sensor_msgs/msg/PointField"]
    fields = [
        field(name="x", offset=0, datatype=_PF_FLOAT32, count=1),
        field(name="y", offset=4, datatype=_PF_FLOAT32, count=1),
        field(name="z", offset=8, datatype=_PF_FLOAT32, count=1),
        field(name="label", offset=12, datatype=_PF_UINT8, count=1),
    ]
    msg = T[POINT_CLOUD2](
        header=_header(t_s, frame_id),
        height=1,
        width=len(pts),
        fields=fields,
        is_bigendian=False,
        point_step=16,
        row_step=16 * len(pts),
        data=np.frombuffer(rec.tobytes(), dtype=np.uint8),
        is_dense=True,
    )
    return bytes(ts.serialize_cdr(msg, POINT_CLOUD2))


def decode_point_cloud(payload: bytes) -> tuple[float, np.ndarray, np.ndarray, str]:
    """``(t_s, points (N, 3) float32, labels (N,) uint8, frame_id)`` of a cloud written by
    ``encode_point_cloud`` (fields x, y, z float32 and label uint8 at their offsets)."""
    msg = _deserialize(bytes(payload), POINT_CLOUD2)
    layout = {f.name: (int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields}
    want = {
        "x": (0, _PF_FLOAT32, 1),
        "y": (4, _PF_FLOAT32, 1),
        "z": (8, _PF_FLOAT32, 1),
        "label": (12, _PF_UINT8, 1),
    }
    if layout != want or msg.is_bigendian or int(msg.point_step) != 16:
        raise CodecError("bad_type", "point cloud layout is not x, y, z float32 + label uint8 in 16 bytes")
    n = int(msg.height) * int(msg.width)
    data = np.asarray(msg.data, dtype=np.uint8)
    if n > MAX_POINTS or len(data) != 16 * n or int(msg.row_step) != 16 * int(msg.width):
        raise CodecError("bad_shape", f"point cloud of {n} points has {len(data)} data bytes")
    rec = data.view([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("label", "u1"), ("_", "V3")])
    pts = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float32)
    if not np.all(np.isfinite(pts)):
        raise CodecError("non_finite", "point cloud has non-finite points")
    return _stamp_s(msg), pts, rec["label"].astype(np.uint8), str(msg.header.frame_id)


# ---------------------------------------------------------------------------------------------- depth frame
def depth_frame_from_ros(image: bytes, camera_info: bytes, camera_pose: bytes, seq: int = 0) -> DepthFrame:
    """Our ``DepthFrame`` from a depth ``Image``, its ``CameraInfo`` and the camera's ``PoseStamped``
    (``T_world_cam`` of the optical frame). The three must carry the same stamp and image size."""
    t_img, depth, _ = decode_depth_image(image)
    t_info, K, (h, w), _ = decode_camera_info(camera_info)
    t_pose, T, _ = decode_pose_stamped(camera_pose)
    if depth.shape != (h, w):
        raise CodecError("bad_shape", f"image {depth.shape} does not match camera info {(h, w)}")
    if not (t_img == t_info == t_pose):
        raise CodecError("bad_value", f"stamps differ: image {t_img!r}, info {t_info!r}, pose {t_pose!r}")
    return DepthFrame(t_s=t_img, depth_m=depth, K=K, T_world_cam=T, seq=int(seq))


def depth_frame_to_ros(
    frame: DepthFrame, encoding: str = "32FC1", frame_id: str = "camera"
) -> tuple[bytes, bytes, bytes]:
    """``(Image, CameraInfo, PoseStamped)`` CDR payloads of a ``DepthFrame``."""
    depth = np.asarray(frame.depth_m)
    return (
        encode_depth_image(frame.t_s, depth, encoding, frame_id),
        encode_camera_info(frame.t_s, frame.K, depth.shape[1], depth.shape[0], frame_id),
        encode_pose_stamped(frame.t_s, frame.T_world_cam, "world"),
    )
