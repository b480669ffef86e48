"""Rasterizing reference for the projected ellipsoid area: straightforward per-pixel ray tests.

A pixel counts when the ray through its centre hits the ellipsoid at a positive distance. Pixel centres
are at integer pixel coordinates (OpenCV convention, as in the PB-NBV reference code), so the image is
the rectangle [-0.5, W - 0.5] x [-0.5, H - 0.5] used by the fast scorer. Independent of the conic
algebra of ``projection.py`` on purpose: only the pixels inside the projected bounding box of a sphere
enclosing the ellipsoid are tested (the whole image when that sphere reaches the camera plane), which
is cheap to bound and cannot miss a pixel. Handles ellipsoids straddling the camera plane and cameras
inside an ellipsoid exactly, so the fast scorer uses it for those (rare) cases.
"""

from __future__ import annotations

import numpy as np

from mapping.camera import Camera
from planner.ellipsoids import Ellipsoids


def _pixel_box(c: np.ndarray, radius: float, cam: Camera) -> tuple[int, int, int, int]:
    """Inclusive pixel ranges (u0, u1, v0, v1) that can see a sphere (c, radius); whole image if near."""
    if c[2] - radius <= 1e-9:
        return 0, cam.width - 1, 0, cam.height - 1
    corners = c[None, :] + radius * np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    u = cam.fx * corners[:, 0] / corners[:, 2] + cam.cx
    v = cam.fy * corners[:, 1] / corners[:, 2] + cam.cy
    u0, u1 = max(0, int(np.floor(u.min()))), min(cam.width - 1, int(np.ceil(u.max())))
    v0, v1 = max(0, int(np.floor(v.min()))), min(cam.height - 1, int(np.ceil(v.max())))
    return u0, u1, v0, v1


def silhouette_mask(c: np.ndarray, A: np.ndarray, cam: Camera) -> np.ndarray:
    """Boolean image (H, W): pixels whose centre ray hits the camera-frame ellipsoid (c (3,), A (3, 3))."""
    mask = np.zeros((cam.height, cam.width), dtype=bool)
    radius = float(1.0 / np.sqrt(np.linalg.eigvalsh(A)[0]))
    u0, u1, v0, v1 = _pixel_box(c, radius, cam)
    if u0 > u1 or v0 > v1:
        return mask
    uu, vv = np.meshgrid(np.arange(u0, u1 + 1, dtype=float), np.arange(v0, v1 + 1, dtype=float))
    d = np.stack([(uu - cam.cx) / cam.fx, (vv - cam.cy) / cam.fy, np.ones_like(uu)], axis=-1)
    Ad = d @ A  # (h, w, 3); A symmetric
    a = (Ad * d).sum(axis=-1)
    b = -2.0 * (Ad @ c)
    cc = float(c @ A @ c) - 1.0
    disc = b * b - 4.0 * a * cc
    far_root = (-b + np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    mask[v0 : v1 + 1, u0 : u1 + 1] = (disc >= 0.0) & (far_root > 0.0)
    return mask


def ray_hit_counts(centers: np.ndarray, shapes: np.ndarray, cam: Camera, stride: int = 2) -> np.ndarray:
    """Pixel counts (P,) of P camera-frame ellipsoids (centres (P, 3), A (P, 3, 3)) from rays through
    every ``stride``-th pixel centre in u and v, each ray standing for stride^2 pixels.

    The batched form of ``silhouette_mask`` used by the fast scorer for ellipsoids that straddle the
    camera plane: with quadratic features of the ray directions, the three coefficients of every
    ray-ellipsoid quadratic come from matrix products over (P, rays), so hundreds of such pairs cost
    milliseconds. Exact up to the sub-sampling (an error along the silhouette border only).
    """
    uu, vv = np.meshgrid(
        np.arange(stride // 2, cam.width, stride, dtype=float),
        np.arange(stride // 2, cam.height, stride, dtype=float),
    )
    d = np.stack([(uu.ravel() - cam.cx) / cam.fx, (vv.ravel() - cam.cy) / cam.fy, np.ones(uu.size)], axis=1)
    quad = np.stack(
        [
            d[:, 0] ** 2,
            d[:, 1] ** 2,
            d[:, 2] ** 2,
            2 * d[:, 0] * d[:, 1],
            2 * d[:, 0] * d[:, 2],
            2 * d[:, 1] * d[:, 2],
        ],
        axis=1,
    )  # (rays, 6): d^T A d = quad @ [A00, A11, A22, A01, A02, A12]
    out = np.zeros(centers.shape[0])
    for lo in range(0, centers.shape[0], 64):  # chunks keep the (P, rays) temporaries small
        c, A = centers[lo : lo + 64], shapes[lo : lo + 64]
        a6 = np.stack([A[:, 0, 0], A[:, 1, 1], A[:, 2, 2], A[:, 0, 1], A[:, 0, 2], A[:, 1, 2]], axis=1)
        Ac = np.einsum("pij,pj->pi", A, c)
        a = a6 @ quad.T  # (p, rays)
        b = -2.0 * (Ac @ d.T)
        cc = (np.einsum("pi,pi->p", c, Ac) - 1.0)[:, None]
        disc = b * b - 4.0 * a * cc
        far_root_positive = np.sqrt(np.maximum(disc, 0.0)) > b  # (-b + sqrt(disc)) / 2a > 0, a > 0
        out[lo : lo + 64] = ((disc >= 0.0) & far_root_positive).sum(axis=1) * float(stride * stride)
    return out


def raster_areas(T_cam_obj: np.ndarray, ell: Ellipsoids, cam: Camera) -> np.ndarray:
    """Pixel counts (V, E) of every ellipsoid (object frame) seen from every view T_cam_obj (V, 4, 4)."""
    V, E = T_cam_obj.shape[0], ell.count
    out = np.zeros((V, E))
    for v in range(V):
        R, t = T_cam_obj[v, :3, :3], T_cam_obj[v, :3, 3]
        for e in range(E):
            c = R @ ell.centers[e] + t
            out[v, e] = silhouette_mask(c, R @ ell.shape[e] @ R.T, cam).sum()
    return out
