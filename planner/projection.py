"""Fast projected pixel area of ellipsoids, clipped exactly to the image (PB-NBV |Omega|).

For an ellipsoid with camera-frame centre c and dual shape S = A^-1, the image outline is the dual
conic C* = P Q* P^T = S - c c^T (normalised camera), an ellipse whenever the ellipsoid lies wholly in
front of the camera plane. Normalising C*[2, 2] = -1 gives the ellipse centre x0 and shape E (points
(x - x0)^T E^-1 (x - x0) <= 1) in closed form; its area is pi*sqrt(det E). E is computed from its
numerator expanded (``nxx`` ... in ``_project_block``) so that no large terms cancel off axis.

* All views x ellipsoids at once: the six entries of S = R S_obj R^T and the three of c are plain
  matrix products (V, 9) @ (9, E); views go in cache-sized blocks.
* Image border: pixel centres sit at integer coordinates, so the image is [-0.5, W-0.5] x [-0.5, H-0.5].
  Ellipses whose bounding box is inside count fully, disjoint ones count zero, and the rest are clipped
  EXACTLY: by closed-form caps when only one border (or two opposite ones) cut the ellipse, otherwise
  by mapping the ellipse to the unit disc (x = x0 + L u, E = L L^T), where the rectangle becomes a
  convex quadrilateral and the disc-polygon area is a sum over edges of signed (triangle + sector) areas.
* Ellipsoids wholly behind the camera plane count zero. Ellipsoids straddling it (or containing the
  camera) have no elliptic image; they are counted by ray casting (``raster.ray_hit_counts``, batched,
  every 2nd pixel in u and v): rare (a camera within an ellipsoid's reach) and bounded in cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping.camera import Camera
from planner import kernels
from planner.ellipsoids import Ellipsoids
from planner.raster import ray_hit_counts

#: An ellipsoid closer than this to the camera plane (m) is treated as straddling it.
NEAR_PLANE_M = 1e-3
#: Straddling ellipsoids are ray cast through every STRADDLE_STRIDE-th pixel in u and v.
STRADDLE_STRIDE = 2
#: Pairs per processing block (see ``project``).
BLOCK_PAIRS = 16384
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
    V = R.shape[0]
    c = (R.reshape(3 * V, 3) @ ell.centers.T).reshape(V, 3, -1).transpose(1, 0, 2) + t.T[:, :, None]
    S_flat = ell.dual.reshape(ell.count, 9).T  # (9, E)
    S = {(a, b): (R[:, a, :, None] * R[:, b, None, :]).reshape(-1, 9) @ S_flat for a, b in _PAIRS}
    return c, S


def clipped_ellipse_area(
    u0: np.ndarray,
    v0: np.ndarray,
    exx: np.ndarray,
    exy: np.ndarray,
    eyy: np.ndarray,
    box: tuple[float, float, float, float],
) -> np.ndarray:
    """Exact area (n,) of ellipses (centres u0, v0 (n,); shape entries exx, exy, eyy (n,)) inside the
    axis-aligned box (u_lo, u_hi, v_lo, v_hi).

    In unit-disc coordinates the area of disc ∩ polygon is the sum over edges A->B of the signed area
    of disc ∩ triangle(0, A, B) = sector(A, P1) + triangle(0, P1, P2) + sector(P2, B), where P1 P2 is
    the part of the edge inside the disc (empty: P1 = P2). The sectors span only parts OUTSIDE the
    disc, which never contain the centre, so a centre exactly on the border or a corner is exact too.
    Component arrays (n, 4) throughout: numpy reductions over tiny trailing axes are slow.
    """
    u_lo, u_hi, v_lo, v_hi = box
    l00 = np.sqrt(exx)  # Cholesky E = L L^T by hand
    l10 = exy / l00
    l11 = np.sqrt(np.maximum(eyy - l10 * l10, 1e-300))
    cu, cv = np.array([u_lo, u_hi, u_hi, u_lo]), np.array([v_lo, v_lo, v_hi, v_hi])
    du, dv = np.roll(cu, -1) - cu, np.roll(cv, -1) - cv
    ax = (cu[None, :] - u0[:, None]) / l00[:, None]  # edge starts in unit-disc coordinates (n, 4)
    ay = (cv[None, :] - v0[:, None] - l10[:, None] * ax) / l11[:, None]
    dx = du[None, :] / l00[:, None]  # edge vectors (the map is linear)
    dy = (dv[None, :] - l10[:, None] * dx) / l11[:, None]
    a = dx * dx + dy * dy
    b = 2.0 * (ax * dx + ay * dy)
    c = ax * ax + ay * ay - 1.0
    disc = b * b - 4.0 * a * c
    sq = np.sqrt(np.maximum(disc, 0.0))
    s1 = np.clip((-b - sq) / (2.0 * a), 0.0, 1.0)
    s2 = np.clip((-b + sq) / (2.0 * a), 0.0, 1.0)
    s2 = np.where(disc > 0.0, s2, s1)  # no crossing: empty chord
    p1x, p1y = ax + s1 * dx, ay + s1 * dy
    p2x, p2y = ax + s2 * dx, ay + s2 * dy
    bx, by = ax + dx, ay + dy
    signed = (
        np.arctan2(ax * p1y - ay * p1x, ax * p1x + ay * p1y)
        + (p1x * p2y - p1y * p2x)
        + np.arctan2(p2x * by - p2y * bx, p2x * bx + p2y * by)
    ).sum(axis=1)
    return 0.5 * np.abs(signed) * l00 * l11


def _cap(h: np.ndarray) -> np.ndarray:
    """Area of the part of the unit disc beyond a line at signed distance h from its centre (0 for h >= 1)."""
    hc = np.clip(h, -1.0, 1.0)
    return np.arccos(hc) - hc * np.sqrt(1.0 - hc * hc)


def clipped_area(
    u0: np.ndarray,
    v0: np.ndarray,
    exx: np.ndarray,
    exy: np.ndarray,
    eyy: np.ndarray,
    box: tuple[float, float, float, float],
) -> np.ndarray:
    """Exact area (n,) of ellipses inside the box, with a closed form for the common cases.

    When no two ADJACENT border lines cut the ellipse (one border, or the two opposite ones), the parts
    beyond the borders are disjoint caps: area = sqrt(det E) (pi - sum_i cap(h_i)), with h_i the
    distance of the centre to border line i in units of the ellipse's extent across it (the ellipse's
    support width sqrt(E_uu) or sqrt(E_vv)). The rest (a corner involved) goes through the general
    disc-polygon formula of ``clipped_ellipse_area``.
    """
    u_lo, u_hi, v_lo, v_hi = box
    hx, hy = np.sqrt(exx), np.sqrt(eyy)
    h = (np.stack([u0 - u_lo, u_hi - u0]) / hx, np.stack([v0 - v_lo, v_hi - v0]) / hy)
    cut_u, cut_v = (h[0] < 1.0).any(axis=0), (h[1] < 1.0).any(axis=0)
    root_det = np.sqrt(np.maximum(exx * eyy - exy * exy, 0.0))
    area = root_det * (np.pi - _cap(h[0]).sum(axis=0) - _cap(h[1]).sum(axis=0))
    corner = np.flatnonzero(cut_u & cut_v)
    if corner.size:
        area[corner] = clipped_ellipse_area(
            u0[corner], v0[corner], exx[corner], exy[corner], eyy[corner], box
        )
    return area


def _project_block(
    T_cam_obj: np.ndarray, ell: Ellipsoids, cam: Camera, exact_clipping: bool
) -> tuple[np.ndarray, ...]:
    c, S = camera_frame_moments(T_cam_obj, ell)
    px, py, pz = c
    sxx, sxy, syy, sxz, syz, szz = (S[p] for p in _PAIRS)
    half_z = np.sqrt(np.maximum(szz, 0.0))
    behind = pz + half_z <= 0.0
    front = pz - half_z > NEAR_PLANE_M
    m22 = np.where(front, pz * pz - szz, 1.0)
    # E * m22^2 expanded so that no large terms cancel (see the module docstring for E)
    nxx = pz * pz * sxx - 2.0 * px * pz * sxz + px * px * szz - (sxx * szz - sxz * sxz)
    nyy = pz * pz * syy - 2.0 * py * pz * syz + py * py * szz - (syy * szz - syz * syz)
    nxy = pz * pz * sxy - pz * (px * syz + py * sxz) + px * py * szz - (sxy * szz - sxz * syz)
    inv2 = 1.0 / (m22 * m22)
    exx = (cam.fx * cam.fx) * nxx * inv2
    exy = (cam.fx * cam.fy) * nxy * inv2
    eyy = (cam.fy * cam.fy) * nyy * inv2
    u0 = cam.fx * (px * pz - sxz) / m22 + cam.cx
    v0 = cam.fy * (py * pz - syz) / m22 + cam.cy
    u_lo, u_hi, v_lo, v_hi = -0.5, cam.width - 0.5, -0.5, cam.height - 0.5
    hx = np.sqrt(np.maximum(exx, 0.0))
    hy = np.sqrt(np.maximum(eyy, 0.0))
    inside = front & (u0 - hx >= u_lo) & (u0 + hx <= u_hi) & (v0 - hy >= v_lo) & (v0 + hy <= v_hi)
    meets = (u0 + hx > u_lo) & (u0 - hx < u_hi) & (v0 + hy > v_lo) & (v0 - hy < v_hi)
    clipped = front & meets & ~inside
    full = np.pi * np.sqrt(np.maximum(exx * eyy - exy * exy, 0.0))
    area = np.where(inside | (clipped if not exact_clipping else False), full, 0.0)
    if exact_clipping:
        idx = np.flatnonzero(clipped)
        if idx.size:
            area.flat[idx] = clipped_area(
                u0.flat[idx],
                v0.flat[idx],
                exx.flat[idx],
                exy.flat[idx],
                eyy.flat[idx],
                (u_lo, u_hi, v_lo, v_hi),
            )
    return area, pz, behind, clipped, ~behind & ~front


def project(T_cam_obj: np.ndarray, ell: Ellipsoids, cam: Camera, exact_clipping: bool = True) -> Projection:
    """Projected areas of ``ell`` (object frame) in views T_cam_obj (V, 4, 4); every array (V, E).

    ``exact_clipping=False`` counts the full ellipse area whenever its bounding box meets the image
    (the cheaper, border-blind variant; for comparisons only). Views are processed in blocks of about
    ``BLOCK_PAIRS`` pairs so the ~30 temporaries per pair stay in cache (2x faster than one pass).
    """
    V = T_cam_obj.shape[0]
    compiled = kernels.get()
    if compiled is not None:  # the same arithmetic, one compiled pass per pair
        area, depth = np.empty((V, ell.count)), np.empty((V, ell.count))
        behind, clipped, straddling = (np.empty((V, ell.count), dtype=bool) for _ in range(3))
        compiled["project_pairs"](
            np.ascontiguousarray(T_cam_obj[:, :3, :3], dtype=float),
            np.ascontiguousarray(T_cam_obj[:, :3, 3], dtype=float),
            np.ascontiguousarray(ell.centers, dtype=float),
            np.ascontiguousarray(ell.dual, dtype=float),
            np.array([cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height], dtype=float),
            NEAR_PLANE_M,
            exact_clipping,
            area,
            depth,
            behind,
            clipped,
            straddling,
        )
    else:
        step = max(1, BLOCK_PAIRS // max(ell.count, 1))
        parts = [_project_block(T_cam_obj[i : i + step], ell, cam, exact_clipping) for i in range(0, V, step)]
        area, depth, behind, clipped, straddling = (np.concatenate([p[k] for p in parts]) for k in range(5))
    if straddling.any():
        v, e = np.nonzero(straddling)
        R, t = T_cam_obj[v, :3, :3], T_cam_obj[v, :3, 3]
        centers = np.einsum("pij,pj->pi", R, ell.centers[e]) + t
        shapes = np.matmul(np.matmul(R, ell.shape[e]), np.swapaxes(R, 1, 2))
        area[v, e] = ray_hit_counts(centers, shapes, cam, STRADDLE_STRIDE)
    return Projection(area, depth, behind, clipped, straddling)
