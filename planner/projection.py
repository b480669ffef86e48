"""Fast projected pixel area of ellipsoids, clipped exactly to the image (PB-NBV |Omega|).

For an ellipsoid with camera-frame centre c and dual shape S = A^-1, the image outline is the dual
conic C* = P Q* P^T = S - c c^T (normalised camera), an ellipse whenever the ellipsoid lies wholly in
front of the camera plane. Normalising C*[2, 2] = -1 gives the ellipse centre x0 and shape E (points
(x - x0)^T E^-1 (x - x0) <= 1) in closed form; its area is pi*sqrt(det E).

* All views x ellipsoids at once: the six entries of S = R S_obj R^T and the three of c are plain
  matrix products (V, 9) @ (9, E), so a plan's ~140k pairs cost a few milliseconds.
* Image border: pixel centres sit at integer coordinates, so the image is [-0.5, W-0.5] x [-0.5, H-0.5].
  Ellipses whose bounding box is inside count fully, disjoint ones count zero, and the rest are clipped
  EXACTLY: map the ellipse to the unit disc (x = x0 + L u, E = L L^T), the rectangle becomes a convex
  quadrilateral, and the disc-polygon area is a sum over edges of signed (segment + sector) areas.
* Ellipsoids wholly behind the camera plane count zero. Ellipsoids straddling it (or containing the
  camera) have no elliptic image; they are counted by the ray-casting reference (``raster.py``),
  exact and rare (a camera within an ellipsoid's reach of the map).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping.camera import Camera
from planner.ellipsoids import Ellipsoids
from planner.raster import silhouette_mask

#: An ellipsoid closer than this to the camera plane (m) is treated as straddling it.
NEAR_PLANE_M = 1e-3
_PAIRS = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))


@dataclass(frozen=True, eq=False)
class Projection:
    """Per (view, ellipsoid) pair (V, E): ``area`` in pixels inside the image, ``depth_m`` of the centre
    along the optical axis, ``behind`` (wholly behind the camera plane), ``clipped`` (cut by the border),
    ``straddling`` (counted by ray casting)."""

    area: np.ndarray
    depth_m: np.ndarray
    behind: np.ndarray
    clipped: np.ndarray
    straddling: np.ndarray


def camera_frame_moments(
    T_cam_obj: np.ndarray, ell: Ellipsoids
) -> tuple[np.ndarray, dict[tuple[int, int], np.ndarray]]:
    """Centres c (3, V, E) and the six entries S_ab (V, E) of the duals in the camera frames."""
    R = T_cam_obj[:, :3, :3]
    t = T_cam_obj[:, :3, 3]
    c = np.einsum("vai,ei->ave", R, ell.centers) + t.T[:, :, None]
    S_flat = ell.dual.reshape(ell.count, 9).T  # (9, E)
    S = {(a, b): (R[:, a, :, None] * R[:, b, None, :]).reshape(-1, 9) @ S_flat for a, b in _PAIRS}
    return c, S


def clipped_ellipse_area(x0: np.ndarray, E: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    """Exact area (n,) of ellipses (centre x0 (n, 2), shape E (n, 2, 2)) inside the axis-aligned box
    (u_lo, u_hi, v_lo, v_hi)."""
    u_lo, u_hi, v_lo, v_hi = box
    L = np.linalg.cholesky(E)
    corners = np.array([[u_lo, v_lo], [u_hi, v_lo], [u_hi, v_hi], [u_lo, v_hi]])
    # unit-disc coordinates of the corners: solve L u = p - x0 (2x2 lower-triangular, by hand)
    rel = corners[None, :, :] - x0[:, None, :]
    u1 = rel[:, :, 0] / L[:, 0, 0][:, None]
    u2 = (rel[:, :, 1] - L[:, 1, 0][:, None] * u1) / L[:, 1, 1][:, None]
    P = np.stack([u1, u2], axis=-1)  # (n, 4, 2)
    A = P
    B = np.roll(P, -1, axis=1)
    D = B - A
    a = (D * D).sum(-1)
    a = np.where(a > 0.0, a, 1.0)
    b = 2.0 * (A * D).sum(-1)
    c = (A * A).sum(-1) - 1.0
    disc = b * b - 4.0 * a * c
    sq = np.sqrt(np.maximum(disc, 0.0))
    s1 = np.where(disc > 0.0, np.clip((-b - sq) / (2.0 * a), 0.0, 1.0), 0.0)
    s2 = np.where(disc > 0.0, np.clip((-b + sq) / (2.0 * a), 0.0, 1.0), 0.0)
    P1 = A + s1[..., None] * D
    P2 = A + s2[..., None] * D

    def cross(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        return p[..., 0] * q[..., 1] - p[..., 1] * q[..., 0]

    def sector(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        return 0.5 * np.arctan2(cross(p, q), (p * q).sum(-1))

    signed = (sector(A, P1) + 0.5 * cross(P1, P2) + sector(P2, B)).sum(axis=1)
    return np.abs(signed) * L[:, 0, 0] * L[:, 1, 1]


def project(T_cam_obj: np.ndarray, ell: Ellipsoids, cam: Camera, exact_clipping: bool = True) -> Projection:
    """Projected areas of ``ell`` (object frame) in views T_cam_obj (V, 4, 4); every array (V, E).

    ``exact_clipping=False`` counts the full ellipse area whenever its bounding box meets the image
    (the cheaper, border-blind variant; for comparisons only).
    """
    V, n_e = T_cam_obj.shape[0], ell.count
    c, S = camera_frame_moments(T_cam_obj, ell)
    px, py, pz = c
    half_z = np.sqrt(np.maximum(S[2, 2], 0.0))
    behind = pz + half_z <= 0.0
    front = pz - half_z > NEAR_PLANE_M
    straddling = ~behind & ~front
    with np.errstate(divide="ignore", invalid="ignore"):
        m22 = np.where(front, pz * pz - S[2, 2], 1.0)
        x0 = (px * pz - S[0, 2]) / m22
        y0 = (py * pz - S[1, 2]) / m22
        exx = cam.fx * cam.fx * ((S[0, 0] - px * px) / m22 + x0 * x0)
        exy = cam.fx * cam.fy * ((S[0, 1] - px * py) / m22 + x0 * y0)
        eyy = cam.fy * cam.fy * ((S[1, 1] - py * py) / m22 + y0 * y0)
    u0 = cam.fx * x0 + cam.cx
    v0 = cam.fy * y0 + cam.cy
    box = (-0.5, cam.width - 0.5, -0.5, cam.height - 0.5)
    hx = np.sqrt(np.maximum(exx, 0.0))
    hy = np.sqrt(np.maximum(eyy, 0.0))
    inside = front & (u0 - hx >= box[0]) & (u0 + hx <= box[1]) & (v0 - hy >= box[2]) & (v0 + hy <= box[3])
    disjoint = (u0 + hx <= box[0]) | (u0 - hx >= box[1]) | (v0 + hy <= box[2]) | (v0 - hy >= box[3])
    clipped = front & ~inside & ~disjoint
    area = np.zeros((V, n_e))
    full = np.pi * np.sqrt(np.maximum(exx * eyy - exy * exy, 0.0))
    area[inside] = full[inside]
    if exact_clipping and clipped.any():
        idx = np.nonzero(clipped)
        x0c = np.stack([u0[idx], v0[idx]], axis=1)
        Ec = np.stack([np.stack([exx[idx], exy[idx]], -1), np.stack([exy[idx], eyy[idx]], -1)], axis=-2)
        area[idx] = clipped_ellipse_area(x0c, Ec, box)
    elif clipped.any():
        area[clipped] = full[clipped]
    for v, e in zip(*np.nonzero(straddling), strict=True):
        R, t = T_cam_obj[v, :3, :3], T_cam_obj[v, :3, 3]
        area[v, e] = silhouette_mask(R @ ell.centers[e] + t, R @ ell.shape[e] @ R.T, cam).sum()
    return Projection(area, pz, behind, clipped, straddling)
