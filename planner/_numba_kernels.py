"""The numba kernels of ``planner.kernels`` (imported only through it, so numba loads lazily).

Module-level functions: numba caches compiled code on disk only for those (a closure would be
recompiled in every process).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit  # type: ignore[import-not-found,import-untyped,unused-ignore]

D1 = 4.0  # d + 1 for d = 3


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def inv4(m: Any, out: Any) -> None:
    """Inverse of the 4x4 matrix m (flat, row-major) into out by 2x2 sub-determinants (Laplace
    expansion); no allocation: LAPACK's per-call overhead dominated the loop."""
    a00, a01, a02, a03, a10, a11, a12, a13 = m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7]
    a20, a21, a22, a23, a30, a31, a32, a33 = m[8], m[9], m[10], m[11], m[12], m[13], m[14], m[15]
    s0, s1, s2 = a00 * a11 - a10 * a01, a00 * a12 - a10 * a02, a00 * a13 - a10 * a03
    s3, s4, s5 = a01 * a12 - a11 * a02, a01 * a13 - a11 * a03, a02 * a13 - a12 * a03
    c5, c4, c3 = a22 * a33 - a32 * a23, a21 * a33 - a31 * a23, a21 * a32 - a31 * a22
    c2, c1, c0 = a20 * a33 - a30 * a23, a20 * a32 - a30 * a22, a20 * a31 - a30 * a21
    r = 1.0 / (s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0)
    out[0] = (a11 * c5 - a12 * c4 + a13 * c3) * r
    out[1] = (-a01 * c5 + a02 * c4 - a03 * c3) * r
    out[2] = (a31 * s5 - a32 * s4 + a33 * s3) * r
    out[3] = (-a21 * s5 + a22 * s4 - a23 * s3) * r
    out[4] = (-a10 * c5 + a12 * c2 - a13 * c1) * r
    out[5] = (a00 * c5 - a02 * c2 + a03 * c1) * r
    out[6] = (-a30 * s5 + a32 * s2 - a33 * s1) * r
    out[7] = (a20 * s5 - a22 * s2 + a23 * s1) * r
    out[8] = (a10 * c4 - a11 * c2 + a13 * c0) * r
    out[9] = (-a00 * c4 + a01 * c2 - a03 * c0) * r
    out[10] = (a30 * s4 - a31 * s2 + a33 * s0) * r
    out[11] = (-a20 * s4 + a21 * s2 - a23 * s0) * r
    out[12] = (-a10 * c3 + a11 * c1 - a12 * c0) * r
    out[13] = (a00 * c3 - a01 * c1 + a02 * c0) * r
    out[14] = (-a30 * s3 + a31 * s1 - a32 * s0) * r
    out[15] = (a20 * s3 - a21 * s1 + a22 * s0) * r


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def khachiyan(F: Any, u: Any, n: Any, tol: float, max_iter: int, sym: Any, flat: Any, twice: Any) -> None:
    """In place: weights u (C, P) of clusters with features F (C, P, 10) and n (C,) real points."""
    C = F.shape[0]
    X, Xi = np.empty(16), np.empty(16)
    coef, x10 = np.empty(10), np.empty(10)
    M = np.empty(F.shape[1])
    for c in range(C):
        m = n[c]
        for _ in range(max_iter):
            x10[:] = 0.0
            for p in range(m):
                w = u[c, p]
                for q in range(10):
                    x10[q] += w * F[c, p, q]
            for a in range(4):
                for b in range(4):
                    X[4 * a + b] = x10[sym[a, b]]
            inv4(X, Xi)
            for q in range(10):
                coef[q] = Xi[flat[q]] * twice[q]
            j, k = 0, -1
            for p in range(m):
                s = 0.0
                for q in range(10):
                    s += F[c, p, q] * coef[q]
                M[p] = s
                if s > M[j]:
                    j = p
                if u[c, p] > 0.0 and (k < 0 or s < M[k]):
                    k = p
            Mj, Mk, uk = M[j], M[k], u[c, k]
            if not Mj > (1.0 + tol) * D1:
                break
            grow, shrink = 0.0, 0.0
            if D1 - Mk > Mj - D1 and uk < 1.0:
                shrink = min((D1 - Mk) / (D1 * max(Mk - 1.0, 1e-12)), uk / max(1.0 - uk, 1e-12))
            else:
                grow = (Mj - D1) / (D1 * (Mj - 1.0))
            f = 1.0 - grow + shrink
            for p in range(m):
                u[c, p] *= f
            u[c, j] += grow
            u[c, k] -= shrink
            for p in range(m):
                if u[c, p] < 0.0:
                    u[c, p] = 0.0


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def cap(h: float) -> float:
    if h >= 1.0:  # the border misses the ellipse: exactly the 0 the formula gives, without arccos
        return 0.0
    hc = max(h, -1.0)
    return float(np.arccos(hc) - hc * np.sqrt(1.0 - hc * hc))


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def disc_polygon(u0: float, v0: float, exx: float, exy: float, eyy: float, box: Any) -> float:
    u_lo, u_hi, v_lo, v_hi = box[0], box[1], box[2], box[3]
    l00 = np.sqrt(exx)
    l10 = exy / l00
    l11 = np.sqrt(max(eyy - l10 * l10, 1e-300))
    cu = (u_lo, u_hi, u_hi, u_lo)
    cv = (v_lo, v_lo, v_hi, v_hi)
    signed = 0.0
    for e in range(4):
        du = cu[(e + 1) % 4] - cu[e]
        dv = cv[(e + 1) % 4] - cv[e]
        ax = (cu[e] - u0) / l00
        ay = (cv[e] - v0 - l10 * ax) / l11
        dx = du / l00
        dy = (dv - l10 * dx) / l11
        a = dx * dx + dy * dy
        b = 2.0 * (ax * dx + ay * dy)
        cc = ax * ax + ay * ay - 1.0
        disc = b * b - 4.0 * a * cc
        sq = np.sqrt(max(disc, 0.0))
        s1 = min(max((-b - sq) / (2.0 * a), 0.0), 1.0)
        s2 = min(max((-b + sq) / (2.0 * a), 0.0), 1.0) if disc > 0.0 else s1
        p1x, p1y = ax + s1 * dx, ay + s1 * dy
        p2x, p2y = ax + s2 * dx, ay + s2 * dy
        bx, by = ax + dx, ay + dy
        signed += (
            np.arctan2(ax * p1y - ay * p1x, ax * p1x + ay * p1y)
            + (p1x * p2y - p1y * p2x)
            + np.arctan2(p2x * by - p2y * bx, p2x * bx + p2y * by)
        )
    return 0.5 * abs(signed) * l00 * l11


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def project_pairs(
    R: Any, t: Any, centers: Any, dual: Any, cam: Any, near: float, exact: bool,
    area: Any, depth: Any, behind: Any, clipped: Any, straddling: Any,
) -> None:  # fmt: skip
    """Per (view, ellipsoid): the numpy ``projection._project_block`` + ``clipped_area``, fused."""
    fx, fy, cx, cy, w, h = cam[0], cam[1], cam[2], cam[3], cam[4], cam[5]
    box = np.array([-0.5, w - 0.5, -0.5, h - 0.5])
    RR = np.empty((6, 9))  # per view: R_ai R_bj for the six entries (a, b) of S = R S_obj R^T
    pairs = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))
    for v in range(R.shape[0]):
        for q in range(6):
            a, b = pairs[q]
            for i in range(3):
                for j in range(3):
                    RR[q, 3 * i + j] = R[v, a, i] * R[v, b, j]
        for e in range(centers.shape[0]):
            ox, oy, oz = centers[e, 0], centers[e, 1], centers[e, 2]
            px = R[v, 0, 0] * ox + R[v, 0, 1] * oy + R[v, 0, 2] * oz + t[v, 0]
            py = R[v, 1, 0] * ox + R[v, 1, 1] * oy + R[v, 1, 2] * oz + t[v, 1]
            pz = R[v, 2, 0] * ox + R[v, 2, 1] * oy + R[v, 2, 2] * oz + t[v, 2]
            sxx = sxy = syy = sxz = syz = szz = 0.0
            for i in range(9):
                d = dual[e, i // 3, i % 3]
                sxx += RR[0, i] * d
                sxy += RR[1, i] * d
                syy += RR[2, i] * d
                sxz += RR[3, i] * d
                syz += RR[4, i] * d
                szz += RR[5, i] * d
            half_z = np.sqrt(max(szz, 0.0))
            is_behind = pz + half_z <= 0.0
            front = pz - half_z > near
            depth[v, e] = pz
            behind[v, e] = is_behind
            straddling[v, e] = not is_behind and not front
            clipped[v, e] = False
            area[v, e] = 0.0
            if not front:
                continue
            m22 = pz * pz - szz
            nxx = pz * pz * sxx - 2.0 * px * pz * sxz + px * px * szz - (sxx * szz - sxz * sxz)
            nyy = pz * pz * syy - 2.0 * py * pz * syz + py * py * szz - (syy * szz - syz * syz)
            nxy = pz * pz * sxy - pz * (px * syz + py * sxz) + px * py * szz - (sxy * szz - sxz * syz)
            inv2 = 1.0 / (m22 * m22)
            exx = (fx * fx) * nxx * inv2
            exy = (fx * fy) * nxy * inv2
            eyy = (fy * fy) * nyy * inv2
            u0 = fx * (px * pz - sxz) / m22 + cx
            v0 = fy * (py * pz - syz) / m22 + cy
            area[v, e], clipped[v, e] = ellipse_area(u0, v0, exx, exy, eyy, box, exact)


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def ellipse_area(
    u0: float, v0: float, exx: float, exy: float, eyy: float, box: Any, exact: bool
) -> tuple[float, bool]:  # fmt: skip
    """Area (px^2) of the image ellipse (centre u0, v0; second moments exx, exy, eyy) inside ``box``
    (u_min, u_max, v_min, v_max), and whether the box clips it (``exact`` False: the full area)."""
    hx = np.sqrt(max(exx, 0.0))
    hy = np.sqrt(max(eyy, 0.0))
    inside = u0 - hx >= box[0] and u0 + hx <= box[1] and v0 - hy >= box[2] and v0 + hy <= box[3]
    meets = u0 + hx > box[0] and u0 - hx < box[1] and v0 + hy > box[2] and v0 - hy < box[3]
    full = np.pi * np.sqrt(max(exx * eyy - exy * exy, 0.0))
    if inside:
        return full, False
    if not meets:
        return 0.0, False
    if not exact:
        return full, True
    sx, sy = np.sqrt(exx), np.sqrt(eyy)
    h0, h1 = (u0 - box[0]) / sx, (box[1] - u0) / sx
    h2, h3 = (v0 - box[2]) / sy, (box[3] - v0) / sy
    if (h0 < 1.0 or h1 < 1.0) and (h2 < 1.0 or h3 < 1.0):
        return disc_polygon(u0, v0, exx, exy, eyy, box), True
    root_det = np.sqrt(max(exx * eyy - exy * exy, 0.0))
    return root_det * (np.pi - (cap(h0) + cap(h1)) - (cap(h2) + cap(h3))), True


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def rank_weights(key: Any, powers: Any, out: Any) -> None:
    """Per row of key (V, E): out[v, e] = powers[rank of e], ranks by a stable insertion sort (equal
    keys keep their order, as numpy's stable argsort; keys must not be NaN)."""
    E = key.shape[1]
    order = np.empty(E, dtype=np.int64)
    for v in range(key.shape[0]):
        for e in range(E):
            j = e
            while j > 0 and key[v, order[j - 1]] > key[v, e]:
                order[j] = order[j - 1]
                j -= 1
            order[j] = e
        for r in range(E):
            out[v, order[r]] = powers[r]
