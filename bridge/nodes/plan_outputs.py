"""What the planner service publishes after each answered plan, beside the reply (docs/wire.md).

- ``robot/{id}/view``: the chosen view's camera pose (optical frame) as CDR ``geometry_msgs/PoseStamped``,
  stamped at the execution time; ``robot/{id}/goal``: the chosen base pose (z = 0, yaw) the same way;
- ``robot/{id}/map``: the map's occupied (label 2) and frontier (label 3) voxel centres as CDR
  ``sensor_msgs/PointCloud2`` in the estimated object frame, at most every ``map_period_s``;
- ``robot/{id}/plan/log``: JSON ``{"v", "kind": "plan_log", "frames", "request", "best_index",
  "base_pose", "expected_score", "degraded"}`` -- the request as it came and what was chosen, which is
  what a recording needs to ask the same questions again on replay.

With a ``[ros]`` mode the view, goal and map also go out on their ROS 2 keys (``bridge.wire.ros_keys``),
with rmw_zenoh's attachment. ``viewer`` draws the map, proxy and plan of the service: any object with
the ``PlanView`` methods, passed in by the caller (the CLI gives ``bridge.viewer``'s); a node never imports
a viewer, and without one ``NoView`` does nothing.
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from bridge.wire.keys import check_id
from bridge.wire.ros_keys import RosConfig, RosKeys, encode_attachment, make_gid
from bridge.wire.ros_sensors import POINT_CLOUD2, POSE_STAMPED, encode_point_cloud, encode_pose_stamped

if TYPE_CHECKING:
    from bridge.wire.keys import Keys

log = logging.getLogger(__name__)

OCCUPIED_LABEL, FRONTIER_LABEL = 2, 3
CDR_POSE = f"application/cdr;{POSE_STAMPED}"
CDR_CLOUD = f"application/cdr;{POINT_CLOUD2}"


def robot_key(keys: Keys, robot_id: str, leaf: str) -> str:
    """``{prefix}/v1/robot/{id}/{leaf}``."""
    return f"{keys.root}/robot/{check_id(robot_id, 'robot id', allow_wildcard=False)}/{leaf}"


def map_cloud(voxel_map: Any) -> tuple[np.ndarray, np.ndarray]:
    """Occupied and frontier voxel centres (N, 3) with labels (N,) uint8."""
    from mapping import Label

    occ, fr = voxel_map.centers(Label.OCCUPIED), voxel_map.frontier()
    labels = np.concatenate([np.full(len(occ), OCCUPIED_LABEL), np.full(len(fr), FRONTIER_LABEL)])
    return np.concatenate([occ.reshape(-1, 3), fr.reshape(-1, 3)]), labels.astype(np.uint8)


class PlanView(Protocol):
    """What the planner's outputs draw on: the calls ``_draw`` makes (``bridge.viewer``'s viewers)."""

    enabled: bool

    def step(self, k: int, t_s: float) -> None: ...
    def voxel_map(self, T_world_obj: Any, voxel_map: Any) -> None: ...
    def proxy(self, proxy: Any) -> None: ...
    def belief(self, name: str, belief: Any, samples_xy: Any = None) -> None: ...
    def plan(self, result: Any, K: Any, size_wh: tuple[int, int]) -> None: ...


class NoView:
    """The view when none is given: ``enabled`` False, so nothing is drawn."""

    enabled = False

    def step(self, k: int, t_s: float) -> None:
        pass

    def voxel_map(self, T_world_obj: Any, voxel_map: Any) -> None:
        pass

    def proxy(self, proxy: Any) -> None:
        pass

    def belief(self, name: str, belief: Any, samples_xy: Any = None) -> None:
        pass

    def plan(self, result: Any, K: Any, size_wh: tuple[int, int]) -> None:
        pass


class PlanOutputs:
    """Called by the planner node's loop after each answered plan (one thread; never raises)."""

    def __init__(
        self, keys: Keys, ros: RosConfig | None = None, viewer: PlanView | None = None, node_id: str = "p0"
    ) -> None:
        self.keys = keys
        self.ros = ros or RosConfig()
        self.ros_keys = RosKeys(self.ros) if self.ros.mode != "off" else None
        self.viewer: PlanView = viewer if viewer is not None else NoView()
        self.node_id = node_id
        self._last_map: dict[str, float] = {}
        self._seq = 0
        self._proxies: dict[str, Any] = {}

    def _put(
        self, session: Any, key: str, payload: bytes, encoding: str, msgtype: str | None, t_s: float
    ) -> None:
        session.put(key, payload, encoding=encoding)
        if self.ros_keys is None or msgtype is None:
            return
        ros_key = self.ros_keys.publication(key, msgtype)
        if ros_key == key:  # zenoh-bridge-ros2dds without a namespace: our key already is the topic
            return
        attachment = None
        if self.ros_keys.needs_attachment:
            self._seq += 1
            gid = make_gid(self.node_id, ros_key)
            attachment = encode_attachment(self._seq, round(t_s * 1e9), gid)
        session.put(ros_key, payload, attachment=attachment)  # ROS 2 bridges set and expect no encoding

    def on_plan(self, session: Any, plan: Any, robot: Any, current: Any, predicted: Any, result: Any) -> None:
        try:
            self._publish(session, plan, robot, current, predicted, result)
        except Exception as exc:  # an output must never fail a plan that was answered
            log.warning(
                "planner: plan outputs for robot %s failed: %s: %s", plan.robot_id, type(exc).__name__, exc
            )

    def _publish(
        self, session: Any, plan: Any, robot: Any, current: Any, predicted: Any, result: Any
    ) -> None:
        from bridge.wire.plans import PlanLog, encode_plan_log
        from mapping.geometry import planar_T

        rid, req = plan.robot_id, plan.request
        t_exec = float(req.t_exec_s)
        x, y, yaw = (float(v) for v in result.best.base_pose)
        self._put(
            session,
            robot_key(self.keys, rid, "view"),
            encode_pose_stamped(t_exec, result.best.T_world_cam),
            CDR_POSE,
            POSE_STAMPED,
            t_exec,
        )
        self._put(
            session,
            robot_key(self.keys, rid, "goal"),
            encode_pose_stamped(t_exec, planar_T(x, y, yaw)),
            CDR_POSE,
            POSE_STAMPED,
            t_exec,
        )
        log_entry = PlanLog(
            frames=plan.frames_expected,
            request=req,
            episode_id=plan.episode_id,
            best_index=int(result.best_index),
            base_pose=(x, y, yaw),
            expected_score=float(result.expected_score),
            degraded=bool(result.degraded),
        )
        log_key = robot_key(self.keys, rid, "plan/log")
        session.put(log_key, encode_plan_log(log_entry), encoding="application/json")
        now = time.monotonic()
        if self.ros.map_period_s > 0 and now - self._last_map.get(rid, -math.inf) >= self.ros.map_period_s:
            self._last_map[rid] = now
            pts, labels = map_cloud(robot.session.voxel_map)
            self._put(
                session,
                robot_key(self.keys, rid, "map"),
                encode_point_cloud(req.t_s, pts, labels),
                CDR_CLOUD,
                POINT_CLOUD2,
                float(req.t_s),
            )
        if self.viewer.enabled:
            self._draw(plan, robot, current, predicted, result)

    def _proxy_of(self, robot_id: str, config: Any) -> Any:
        """A proxy of the view's own (its warm start must not touch the planner's)."""
        from planner import EllipsoidProxy

        if robot_id not in self._proxies:
            self._proxies.clear()  # one robot drawn at a time is what a view can show
            self._proxies[robot_id] = EllipsoidProxy.from_config(config)
        return self._proxies[robot_id]

    def _draw(self, plan: Any, robot: Any, current: Any, predicted: Any, result: Any) -> None:
        from planner.proxy import VoxelSets

        v, req, s = self.viewer, plan.request, robot.session
        v.step(int(req.iteration), float(req.t_exec_s))
        v.voxel_map(s.fusion_pose(current), s.voxel_map)
        v.proxy(self._proxy_of(plan.robot_id, s.config).fit(VoxelSets.from_map(s.voxel_map)))
        v.belief("current", current)
        v.belief("predicted", predicted, result.samples[:, :2])  # the samples the planner scored
        cam = s.config.camera
        v.plan(result, cam.K, (cam.width, cam.height))
