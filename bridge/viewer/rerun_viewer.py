"""The rerun view: one explicit ``RecordingStream`` (never rerun's global), timelines ``step`` and ``time``.

Entity paths (world z up; the estimated object frame carries the map and the proxy):

- ``world/estimate`` (the estimated object frame) with ``map/occupied``, ``map/free``, ``map/frontier``
  (voxel centres by label) and ``proxy/frontier``, ``proxy/occupied`` (the ellipsoids the score projects);
- ``world/truth`` (the true object frame, simulation only) with ``points`` (the object's surface);
- ``world/candidates`` (every candidate camera position, coloured by expected score; grey: unreachable),
  ``world/view`` (the chosen view's frustum), ``world/camera`` (the depth camera and its image);
- ``world/belief/current`` and ``world/belief/predicted`` (mean, 2-sigma ellipse; ``samples``: the Monte
  Carlo object positions), ``world/measurement``, ``world/robot``;
- ``metrics/<name>`` (completeness over time).
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from bridge.viewer.spec import ViewerSpec

log = logging.getLogger(__name__)

_MAX_FREE = 20_000
_GREY = (140, 140, 140, 120)
_COLOURS = {
    "occupied": (40, 160, 255),
    "free": (200, 200, 200, 40),
    "frontier": (255, 150, 0),
    "proxy_frontier": (255, 150, 0, 90),
    "proxy_occupied": (40, 160, 255, 90),
    "truth": (80, 200, 80),
    "current": (200, 60, 200),
    "predicted": (255, 60, 60),
}


def score_colours(scores: np.ndarray) -> np.ndarray:
    """(N, 3) uint8: dark blue (lowest) to yellow (highest) over the finite scores; NaN -> grey."""
    s = np.asarray(scores, dtype=float)
    out = np.tile(np.array(_GREY[:3], dtype=np.uint8), (len(s), 1))
    ok = np.isfinite(s)
    if ok.any():
        lo, hi = float(s[ok].min()), float(s[ok].max())
        u = (s[ok] - lo) / (hi - lo) if hi > lo else np.ones(int(ok.sum()))
        out[ok] = np.stack([40 + 215 * u, 20 + 210 * u, 120 * (1 - u)], axis=1).astype(np.uint8)
    return out


def ellipse_outline(mean_xy: np.ndarray, cov_xy: np.ndarray, n_sigma: float = 2.0, n: int = 64) -> np.ndarray:
    """(n + 1, 3) points of the ``n_sigma`` ellipse of a 2-D Gaussian on the ground (z = 0)."""
    w, V = np.linalg.eigh(0.5 * (cov_xy + cov_xy.T))
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    circle = np.stack([np.cos(a), np.sin(a)], axis=1) * (n_sigma * np.sqrt(np.maximum(w, 0.0)))
    xy = circle @ V.T + np.asarray(mean_xy, dtype=float)
    return np.column_stack([xy, np.zeros(n + 1)])


def ellipsoid_axes(shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Half sizes (E, 3) and quaternions (E, 4, xyzw) of ellipsoids ``(x - c)^T A (x - c) <= 1``."""
    from bridge.wire.ros_sensors import quaternion_from_R

    w, V = np.linalg.eigh(shape)
    half = 1.0 / np.sqrt(np.maximum(w, 1e-12))
    quats = []
    for R in V:
        if np.linalg.det(R) < 0:
            R = R.copy()
            R[:, 2] *= -1
        quats.append(quaternion_from_R(R))
    return half, np.array(quats).reshape(-1, 4)


def _layout() -> Any:
    """The scene large (following the estimated object), completeness and the depth image beside it."""
    import rerun.blueprint as rrb

    scene = rrb.Spatial3DView(
        origin="world", name="scene", eye_controls=rrb.EyeControls3D(tracking_entity="world/estimate")
    )
    side = rrb.Vertical(
        rrb.TimeSeriesView(origin="metrics", name="completeness (%)"),
        rrb.Spatial2DView(origin="world/camera", name="depth camera"),
    )
    return rrb.Blueprint(rrb.Horizontal(scene, side, column_shares=[3, 1]), collapse_panels=True)


class RerunViewer:
    """Logs an episode to rerun (see the module docstring for what goes where)."""

    enabled = True

    def __init__(self, spec: ViewerSpec, app_id: str = "mua-nbv", recording_id: str | None = None) -> None:
        import rerun as rr

        self._rr = rr
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id)
        if spec.kind == "save":
            self.rec.save(spec.target)
        elif spec.kind == "connect":
            self.rec.connect_grpc(spec.target)
        elif spec.kind == "spawn":
            self.rec.spawn()
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.rec.send_blueprint(_layout())
        log.info("viewer: rerun %s %s", spec.kind, spec.target)

    def step(self, k: int, t_s: float) -> None:
        """Later calls land at planning iteration ``k`` and source time ``t_s``."""
        self.rec.set_time("step", sequence=int(k))
        self.rec.set_time("time", duration=float(t_s))

    def _frame(self, path: str, T: np.ndarray) -> None:
        T = np.asarray(T, dtype=float)
        self.rec.log(path, self._rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))

    def voxel_map(self, T_world_obj: np.ndarray, voxel_map: Any) -> None:
        """The map by label and its frontier, in the estimated object frame."""
        from mapping import Label

        rr = self._rr
        self._frame("world/estimate", T_world_obj)
        r = 0.5 * float(voxel_map.resolution)
        free = voxel_map.centers(Label.FREE)
        free = free[:: max(1, len(free) // _MAX_FREE + 1)] if len(free) > _MAX_FREE else free
        for name, pts, radius in (
            ("occupied", voxel_map.centers(Label.OCCUPIED), r),
            ("free", free, 0.2 * r),
            ("frontier", voxel_map.frontier(), 0.8 * r),
        ):
            self.rec.log(f"world/estimate/map/{name}", rr.Points3D(pts, radii=radius, colors=_COLOURS[name]))

    def proxy(self, proxy: Any) -> None:
        """The frontier and occupied ellipsoids of a ``ProxyResult`` (object frame)."""
        for name, ell in (("frontier", proxy.frontier), ("occupied", proxy.occupied)):
            half, quats = ellipsoid_axes(ell.shape) if ell.count else (np.zeros((0, 3)), np.zeros((0, 4)))
            self.rec.log(
                f"world/estimate/proxy/{name}",
                self._rr.Ellipsoids3D(
                    centers=ell.centers, half_sizes=half, quaternions=quats, colors=_COLOURS[f"proxy_{name}"]
                ),
            )

    def plan(self, result: Any, K: np.ndarray, size_wh: tuple[int, int]) -> None:
        """Every candidate coloured by expected score and the chosen view's frustum."""
        rr = self._rr
        cands = result.candidates
        pos = np.array([np.asarray(c.T_world_cam)[:3, 3] for c in cands]).reshape(-1, 3)
        scores = np.array([c.score if c.feasible else np.nan for c in cands], dtype=float)
        labels = [f"{i}: {s:.3g}" for i, s in enumerate(scores)]
        self.rec.log(
            "world/candidates", rr.Points3D(pos, radii=0.03, colors=score_colours(scores), labels=labels)
        )
        self._frame("world/view", result.best.T_world_cam)
        self.rec.log(
            "world/view",
            rr.Pinhole(
                image_from_camera=np.asarray(K, dtype=float),
                resolution=list(size_wh),
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.4,
                color=(255, 60, 60),
            ),
        )
        x, y, yaw = (float(v) for v in result.best.base_pose)
        self.rec.log(
            "world/robot",
            rr.Arrows3D(origins=[[x, y, 0.0]], vectors=[[0.4 * math.cos(yaw), 0.4 * math.sin(yaw), 0.0]]),
        )

    def camera(self, frame: Any) -> None:
        """The depth frame as the camera saw it (pose, intrinsics, depth image)."""
        rr = self._rr
        depth = np.asarray(frame.depth_m, dtype=np.float32)
        self._frame("world/camera", frame.T_world_cam)
        self.rec.log(
            "world/camera",
            rr.Pinhole(
                image_from_camera=np.asarray(frame.K, dtype=float),
                resolution=[depth.shape[1], depth.shape[0]],
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.3,
            ),
        )
        self.rec.log(
            "world/camera/depth", rr.DepthImage(np.nan_to_num(depth, nan=0.0, posinf=0.0), meter=1.0)
        )

    def belief(self, name: str, belief: Any, samples_xy: np.ndarray | None = None) -> None:
        """A belief's mean and 2-sigma position ellipse on the ground; optional Monte Carlo samples."""
        rr = self._rr
        mean = np.asarray(belief.mean, dtype=float)
        cov = np.asarray(belief.cov, dtype=float)[:2, :2]
        colour = _COLOURS.get(name, (255, 255, 255))
        base = f"world/belief/{name}"
        self.rec.log(f"{base}/mean", rr.Points3D([[mean[0], mean[1], 0.0]], radii=0.04, colors=colour))
        self.rec.log(f"{base}/ellipse", rr.LineStrips3D([ellipse_outline(mean[:2], cov)], colors=colour))
        if samples_xy is not None:
            s = np.asarray(samples_xy, dtype=float).reshape(-1, 2)
            pts = np.column_stack([s, np.zeros(len(s))])
            self.rec.log(f"{base}/samples", rr.Points3D(pts, radii=0.015, colors=colour))

    def measurement(self, xy: np.ndarray) -> None:
        x, y = (float(v) for v in np.asarray(xy).reshape(2))
        self.rec.log("world/measurement", self._rr.Points3D([[x, y, 0.0]], radii=0.05, colors=(255, 255, 0)))

    def truth(self, T_world_obj: np.ndarray, points_obj: np.ndarray | None = None) -> None:
        """The true object frame; its surface points once (static, in the object frame)."""
        self._frame("world/truth", T_world_obj)
        if points_obj is not None:
            self.rec.log(
                "world/truth/points",
                self._rr.Points3D(np.asarray(points_obj), radii=0.006, colors=_COLOURS["truth"]),
                static=True,
            )

    def scalar(self, name: str, value: float) -> None:
        self.rec.log(f"metrics/{name}", self._rr.Scalars(float(value)))

    def close(self) -> None:
        """Flush and end the stream (the .rrd gets its footer)."""
        try:
            self.rec.flush()
            self.rec.disconnect()
        except Exception as exc:  # closing a viewer must never fail a run
            log.warning("viewer: closing failed: %s", exc)
