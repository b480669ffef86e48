"""The pybullet world: one explicit DIRECT client, the target mesh, a robot body, a depth camera.

No ground plane is created, so a depth image contains only the target (background = 0, no return).
The robot is a small box that carries the camera of ``mapping.Camera``; it is excluded from depth by
the segmentation mask, so it never occludes or pollutes the target's depth.
"""

from __future__ import annotations

import logging
import math
from types import TracebackType

import numpy as np

from mapping.camera import Camera
from sim.errors import SimError
from sim.meshes import TargetMesh
from sim.render import T_world_cam_of, linearise_depth, projection_matrix, view_matrix

log = logging.getLogger(__name__)


def _quat_yaw(yaw_rad: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw_rad / 2.0), math.cos(yaw_rad / 2.0)]


class World:
    """A pybullet DIRECT world with one target and one robot; use as a context manager or call ``close``."""

    def __init__(self, target: TargetMesh, camera: Camera | None = None) -> None:
        import pybullet
        from pybullet_utils import bullet_client

        self.target = target
        self.camera = camera or Camera()
        self._p = pybullet
        self.client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        # Depth range of the frustum = camera range; returns outside it are dropped anyway.
        self._near = self.camera.min_depth_m
        self._far = self.camera.max_depth_m
        self._proj = projection_matrix(self.camera, self._near, self._far)
        visual = self.client.createVisualShape(
            pybullet.GEOM_MESH,
            vertices=np.asarray(target.vertices, dtype=float).tolist(),
            indices=np.asarray(target.triangles, dtype=int).reshape(-1).tolist(),
            rgbaColor=[0.8, 0.7, 0.6, 1.0],
        )
        if visual < 0:
            raise SimError(f"pybullet refused the mesh of target {target.name!r}")
        self.target_id = self.client.createMultiBody(baseMass=0.0, baseVisualShapeIndex=visual)
        robot_visual = self.client.createVisualShape(
            pybullet.GEOM_BOX, halfExtents=[0.2, 0.15, 0.1], rgbaColor=[0.2, 0.3, 0.8, 1.0]
        )
        self.robot_id = self.client.createMultiBody(
            baseMass=0.0, baseVisualShapeIndex=robot_visual, basePosition=[0.0, 0.0, 0.1]
        )
        self.robot_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.object_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def set_object_pose(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Place the object frame at planar pose (x, y, yaw) on the ground."""
        self.client.resetBasePositionAndOrientation(self.target_id, [x_m, y_m, 0.0], _quat_yaw(yaw_rad))
        self.object_pose = (float(x_m), float(y_m), float(yaw_rad))

    def set_robot_pose(self, x_m: float, y_m: float, yaw_rad: float) -> None:
        """Teleport the robot base to planar pose (x, y, yaw)."""
        self.client.resetBasePositionAndOrientation(self.robot_id, [x_m, y_m, 0.1], _quat_yaw(yaw_rad))
        self.robot_pose = (float(x_m), float(y_m), float(yaw_rad))

    def T_world_cam(self) -> np.ndarray:
        """Optical-frame pose (4, 4) of the robot's camera at its current pose."""
        return T_world_cam_of(self.robot_pose, self.camera)

    def render_depth(
        self,
        T_world_cam: np.ndarray | None = None,
        *,
        noise_sigma_m: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> np.ndarray:
        """Metric z-depth (H, W) float32 of the target seen from ``T_world_cam`` (default: robot camera).

        Pixels without the target, or outside the camera's depth range, are 0. ``noise_sigma_m`` > 0 adds
        N(0, sigma^2) to every valid pixel, drawn from ``rng`` (required then, so noise is reproducible).
        """
        cam = self.camera
        T = self.T_world_cam() if T_world_cam is None else np.asarray(T_world_cam, dtype=float)
        _, _, _, zbuf, seg = self.client.getCameraImage(
            cam.width,
            cam.height,
            view_matrix(T),
            self._proj,
            renderer=self._p.ER_TINY_RENDERER,
        )
        zbuf = np.asarray(zbuf, dtype=np.float64).reshape(cam.height, cam.width)
        seg = np.asarray(seg).reshape(cam.height, cam.width)
        depth = linearise_depth(zbuf, self._near, self._far)
        valid = (seg == self.target_id) & (depth >= cam.min_depth_m) & (depth <= cam.max_depth_m)
        if noise_sigma_m > 0.0:
            if rng is None:
                raise SimError("depth noise needs an explicit np.random.Generator")
            depth = depth + rng.normal(0.0, noise_sigma_m, size=depth.shape)
        return np.where(valid, depth, 0.0).astype(np.float32)

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        client = getattr(self, "client", None)
        if client is not None:
            try:
                client.disconnect()
            except Exception:  # already disconnected: nothing left to release
                log.debug("pybullet client already disconnected")
            self.client = None  # type: ignore[assignment]

    def __enter__(self) -> World:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
