"""What RViz shows of a plan beyond its reply: the predicted belief, its Monte Carlo samples, the proxy.

A plan reply carries the candidates and the choice, not what the score looked at. The node rebuilds
that from what reaches it anyway, for the ``MarkerArray`` (``bridge.ros.markers``):

- the belief predicted to the execution time: asked from the estimator (``belief/at?t=``), the answer
  the planner itself gets;
- the Monte Carlo samples: the ones the plan carries (``PlanResult.samples``, read by ``mc_samples_xy``);
- the ellipsoid proxy: fitted to the last map the planner published for the robot (its ``PointCloud2``,
  at most ``map_period_s`` old) with the ``[planner]`` settings of the node's ``--config``, and placed at
  the predicted object pose. With the same settings file as the planner's, it is the planner's proxy of
  that map.

Each part is optional: no answer from the estimator within ``query_timeout_s`` (or a robot with no
target of its own) draws no belief, no samples and no proxy; no map yet draws no proxy.
"""

from __future__ import annotations

import logging
import threading
from typing import Any

import numpy as np

from bridge.errors import CodecError

log = logging.getLogger(__name__)

OCCUPIED_LABEL, FRONTIER_LABEL = 2, 3  # the map cloud's labels (bridge.nodes.plan_outputs)


def mc_samples_xy(result: Any) -> np.ndarray | None:
    """The plan's Monte Carlo sample positions (N, 2) in world (m), None when it scored none: the
    samples the plan carries (``PlanResult.samples``; map poses when pose tracking is on)."""
    samples = np.asarray(getattr(result, "samples", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    return samples[:, :2] if len(samples) else None


def voxel_sets_of_cloud(payload: bytes, resolution_m: float) -> Any:
    """``planner.proxy.VoxelSets`` (object frame) of a map ``PointCloud2`` (occupied 2, frontier 3)."""
    from bridge.wire.ros_sensors import decode_point_cloud
    from planner.proxy import VoxelSets

    _, points, labels, _ = decode_point_cloud(payload)
    pts = np.asarray(points, dtype=float)
    return VoxelSets(
        frontier=pts[labels == FRONTIER_LABEL],
        occupied=pts[labels == OCCUPIED_LABEL],
        resolution_m=resolution_m,
    )


class PlanView:
    """The predicted belief, samples and proxy of one plan (see the module docstring)."""

    def __init__(
        self,
        planner_config: Any = None,
        resolution_m: float | None = None,
        query_timeout_s: float = 1.0,
    ) -> None:
        from mapping import MapConfig
        from planner import EllipsoidProxy, PlannerConfig

        cfg = planner_config if planner_config is not None else PlannerConfig()
        self.proxy = EllipsoidProxy.from_config(cfg)
        self.min_speed_mps = cfg.min_speed_mps  # None: the belief's own threshold, as the planner
        self.resolution_m = float(resolution_m if resolution_m is not None else MapConfig().resolution)
        self.query_timeout_s = float(query_timeout_s)
        self._maps: dict[str, bytes] = {}
        self._lock = threading.Lock()

    def keep_map(self, robot_id: str, payload: bytes) -> None:
        """The robot's latest map cloud (forwarding thread; read by the robot loop)."""
        with self._lock:
            self._maps[robot_id] = payload

    def predicted(self, session: Any, keys: Any, target_id: str, t_s: float) -> Any:
        """The estimator's belief of ``target_id`` at ``t_s`` (with the planner's low-speed rule), or None."""
        from bridge.wire.beliefs import decode_belief_single

        selector = f"{keys.belief_at(target_id)}?t={float(t_s)!r}"
        for reply in session.get(selector, timeout=self.query_timeout_s):
            if reply.ok is not None:
                try:
                    return decode_belief_single(reply.ok.payload.to_bytes()).with_min_speed(
                        self.min_speed_mps
                    )
                except CodecError as exc:
                    log.warning("ros node: belief of %s at %r unreadable: %s", target_id, t_s, exc)
        return None

    def proxy_of(self, robot_id: str) -> Any:
        """The ellipsoid proxy (object frame) of the robot's last map, or None (no map, or a bad one)."""
        with self._lock:
            payload = self._maps.get(robot_id)
        if payload is None:
            return None
        try:
            return self.proxy.fit(voxel_sets_of_cloud(payload, self.resolution_m))
        except (CodecError, ValueError) as exc:
            log.warning("ros node: no proxy of robot %s's map: %s", robot_id, exc)
            return None

    def markers(
        self, session: Any, keys: Any, target_id: str | None, robot_id: str, req: Any, result: Any
    ) -> list[Any]:
        """The ``belief``, ``samples`` and proxy markers of one plan (none without a predicted belief)."""
        from bridge.ros import markers as ros_markers
        from planner.planner import object_pose

        predicted = None if target_id is None else self.predicted(session, keys, target_id, req.t_exec_s)
        if predicted is None:
            return []
        samples = mc_samples_xy(result)
        out = ros_markers.belief_markers(predicted, samples, req.t_exec_s)
        proxy = self.proxy_of(robot_id)
        if proxy is not None:
            out += ros_markers.proxy_markers(proxy, object_pose(predicted), req.t_exec_s)
        return out
