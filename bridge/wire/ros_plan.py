"""``nav_msgs/srv/GetPlan`` as CDR (the rmw_zenoh plan service of ``mua-nbv ros``), through rosbags.

The request and the response are the same as the native node's (``bridge.ros.plan_service`` has the
mapping): ``start`` = the robot's base pose at the planning time, ``goal.header.stamp`` = the execution
time; the response path is ``[base goal, camera view]``, empty when the plan failed. rosbags' stores have
no service types, so the two halves are registered here from their definitions; the type hash of the
service (what rmw_zenoh puts in keys and tokens) is the one the ROS 2 wheels ship (tested equal).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from bridge.errors import CodecError
from bridge.wire.ros import stamp_from_seconds

GET_PLAN = "nav_msgs/srv/GetPlan"
GET_PLAN_DDS = "nav_msgs::srv::dds_::GetPlan_"
GET_PLAN_HASH = "RIHS01_234f7aff100f5edb8150366601687b027bcdc253db47decb88fff846193fe5e8"
REQUEST = "nav_msgs/srv/GetPlan_Request"
RESPONSE = "nav_msgs/srv/GetPlan_Response"
_REQUEST_DEF = "geometry_msgs/PoseStamped start\ngeometry_msgs/PoseStamped goal\nfloat32 tolerance\n"
_RESPONSE_DEF = "nav_msgs/Path plan\n"


@functools.lru_cache(maxsize=1)
def plan_typestore() -> Any:
    """A Humble typestore with the two halves of GetPlan registered (built once)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    # rosbags files a non-msg name under ``.../msg/``: the store's names, not the wire's (CDR has none)
    for definition, name in ((_REQUEST_DEF, REQUEST), (_RESPONSE_DEF, RESPONSE)):
        types = get_types_from_msg(definition, name)
        ts.register(types)
        _NAMES[name] = next(iter(types))
    return ts


_NAMES: dict[str, str] = {}


def _name(which: str) -> str:
    plan_typestore()
    return _NAMES[which]


def decode_get_plan_request(payload: bytes) -> Any:
    """The request object (``.start``, ``.goal``, ``.tolerance``); ``CodecError`` if it is not one."""
    try:
        return plan_typestore().deserialize_cdr(bytes(payload), _name(REQUEST))
    except Exception as exc:  # rosbags raises whatever its parser hits on garbage
        raise CodecError("bad_cdr", f"not a CDR {REQUEST} ({type(exc).__name__})") from None


def _pose(ts: Any, T: np.ndarray, t_s: float) -> Any:
    from bridge.wire.ros_sensors import quaternion_from_R

    Ty = ts.types
    sec, nsec = stamp_from_seconds(max(t_s, 0.0))
    x, y, z, w = quaternion_from_R(np.asarray(T)[:3, :3])
    p = np.asarray(T, dtype=float)[:3, 3]
    return Ty["geometry_msgs/msg/PoseStamped"](
        header=Ty["std_msgs/msg/Header"](
            stamp=Ty["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="world"
        ),
        pose=Ty["geometry_msgs/msg/Pose"](
            position=Ty["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=Ty["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
        ),
    )


def encode_get_plan_request(T_start: np.ndarray, t_s: float, t_exec_s: float) -> bytes:
    """CDR request: ``start`` = the base pose ``T_start`` (4, 4) at ``t_s``, goal stamped ``t_exec_s``."""
    ts = plan_typestore()
    msg = ts.types[_name(REQUEST)](
        start=_pose(ts, T_start, t_s), goal=_pose(ts, np.eye(4), t_exec_s), tolerance=0.0
    )
    return bytes(ts.serialize_cdr(msg, _name(REQUEST)))


def encode_get_plan_response(result: Any, t_exec_s: float) -> bytes:
    """CDR response: path ``[base goal, camera view]`` of a ``PlanResult``, or empty for ``None``."""
    from mapping.geometry import planar_T

    ts = plan_typestore()
    Ty = ts.types
    poses = []
    if result is not None:
        x, y, yaw = (float(v) for v in result.best.base_pose)
        poses = [_pose(ts, planar_T(x, y, yaw), t_exec_s), _pose(ts, result.best.T_world_cam, t_exec_s)]
    sec, nsec = stamp_from_seconds(max(t_exec_s, 0.0))
    header = Ty["std_msgs/msg/Header"](
        stamp=Ty["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="world"
    )
    msg = Ty[_name(RESPONSE)](plan=Ty["nav_msgs/msg/Path"](header=header, poses=poses))
    return bytes(ts.serialize_cdr(msg, _name(RESPONSE)))


def decode_get_plan_response(payload: bytes) -> Any:
    """The response object (``.plan.poses``); ``CodecError`` if it is not one."""
    try:
        return plan_typestore().deserialize_cdr(bytes(payload), _name(RESPONSE))
    except Exception as exc:
        raise CodecError("bad_cdr", f"not a CDR {RESPONSE} ({type(exc).__name__})") from None
