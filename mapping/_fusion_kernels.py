"""The numba kernels of ``mapping.fusion_kernels`` (imported only through it, so numba loads lazily).

Module-level functions: numba caches compiled code on disk only for those.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit  # type: ignore[import-not-found,import-untyped,unused-ignore]


@njit(cache=True, error_model="numpy")  # type: ignore[untyped-decorator,unused-ignore]
def carve(
    fu: Any, fv: Any, fz: Any, lim: Any, surface: Any, rows: Any, cols: Any, hit: Any, margin: Any,
    out: Any, lo: Any, observed: Any, labels: Any, steps: Any, counts: Any,
) -> int:  # fmt: skip
    """The seen-through voxels of one frame, in C order; returns how many.

    ``fu``/``fv``/``fz`` (3, n_max) float32: the per-axis terms of u z, v z and z (row a: axis a), summed
    as ((x_i + y_j) + z_k) in float32 like the numpy broadcast. ``lim`` float32 (5,): z floor, u and v
    bounds. ``surface`` (R, S) float32 indexed by ``rows[pv]``, ``cols[pu]``. A (j, k) line of voxels
    whose every z is at or below the floor is skipped without projecting it.

    With an empty ``lo`` the flat indices go to ``out``; otherwise each seen-through voxel is updated in
    place (log-odds ``lo`` += steps[0] floored at steps[1], ``observed``, ``labels`` 1 free / 2
    occupied) and ``counts`` gets [newly free, newly occupied]."""
    nx, ny, nz = hit.shape
    zmin, ulo, uhi, vlo, vhi = lim[0], lim[1], lim[2], lim[3], lim[4]
    half = np.float32(0.5)
    update = lo.size > 0
    zmax_k = fz[2, 0]
    for k in range(nz):
        zmax_k = max(zmax_k, fz[2, k])
    zz, uu, vv = np.empty(nz, np.float32), np.empty(nz, np.float32), np.empty(nz, np.float32)
    count = 0
    for i in range(nx):
        for j in range(ny):
            zij = fz[0, i] + fz[1, j]
            if not zij + zmax_k > zmin:  # rounding is monotone: no z of this line passes the floor
                continue
            uij = fu[0, i] + fu[1, j]
            vij = fv[0, i] + fv[1, j]
            # the projection of the whole line first (branch-free, so it vectorizes; a centre at or
            # behind the camera gives inf or NaN here and fails the z test below)
            for k in range(nz):
                zz[k] = zij + fz[2, k]
                uu[k] = (uij + fu[2, k]) / zz[k]
                vv[k] = (vij + fv[2, k]) / zz[k]
            for k in range(nz):
                z, u, v = zz[k], uu[k], vv[k]
                if not (z > zmin and u >= ulo and u < uhi and v >= vlo and v < vhi):
                    continue
                if not z < surface[rows[np.int64(v + half)], cols[np.int64(u + half)]] - margin:
                    continue
                if hit[i, j, k]:
                    continue
                f = (i * ny + j) * nz + k
                count += 1
                if not update:
                    out[count - 1] = f
                    continue
                x = lo[f] + steps[0]
                lo[f] = steps[1] if x < steps[1] else x
                observed[f] = True
                after = 2 if lo[f] > 0.0 else 1
                if labels[f] != after:
                    counts[after - 1] += 1
                labels[f] = after
    return count


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def sampled_hits(
    depth: Any, first: int, stride: int, max_range: Any, a: Any, c: Any, offset: Any, shape: Any,
    z_check: bool, zc_u: Any, zc_v: Any, t_z: Any, z_min: Any, hit: Any,
) -> Any:  # fmt: skip
    """``fusion._sampled_hits`` in one pass over the sampled pixels: marks ``hit`` (flat bool) and
    returns (returns used, returns sampled). ``a`` (3, n_u) and ``c`` (3, n_v) float32 per-axis terms,
    ``offset`` (3,) float32; the z floor test uses float64 ``zc_u`` + ``zc_v`` cast to float32."""
    used, total = 0, 0
    zero = np.float32(0.0)
    for r in range((depth.shape[0] - first + stride - 1) // stride):
        for q in range((depth.shape[1] - first + stride - 1) // stride):
            z = depth[first + r * stride, first + q * stride]
            if not (np.isfinite(z) and z > zero and z <= max_range):
                continue
            total += 1
            flat, ok = 0, True
            for axis in range(3):
                i = np.int64(np.floor(z * (a[axis, q] + c[axis, r]) + offset[axis]))
                if i < 0 or i >= shape[axis]:
                    ok = False
                flat = flat * shape[axis] + i
            if ok and z_check:
                ok = bool(z * np.float32(zc_u[q] + zc_v[r]) + t_z >= z_min)
            if ok:
                used += 1
                hit[flat] = True
    return used, total


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def pooled_table(depth: Any, max_range: Any, b: int, out: Any) -> None:
    """``carve``'s pooled surface table: out (2 ceil(H / b), 2 ceil(W / b)) float32 holds, at (2r + s,
    2q + t), the minimum over blocks r..r+s and q..q+t of each block's smallest return (> 0, +inf
    included) capped at ``max_range`` (``max_range`` for a block without one); the last row and column
    repeat the last block, as ``carve._pair_min``."""
    h, w = depth.shape
    nh, nw = (h + b - 1) // b, (w + b - 1) // b
    blocks = np.empty((nh, nw), dtype=np.float32)
    inf = np.float32(np.inf)
    col = np.empty(w, dtype=np.float32)
    for r in range(nh):
        col[:] = max_range
        for v in range(r * b, min(r * b + b, h)):  # down the block's rows: contiguous, vectorizes
            for u in range(w):
                x = depth[v, u]
                col[u] = min(col[u], x if x > 0.0 else inf)  # NaN, 0 and -inf are no return
        for q in range(nw):
            m = col[q * b]
            for u in range(q * b + 1, min(q * b + b, w)):
                m = min(m, col[u])
            blocks[r, q] = m
    for r in range(nh):
        r1 = min(r + 1, nh - 1)
        for q in range(nw):
            q1 = min(q + 1, nw - 1)
            a, bq, c, d = blocks[r, q], blocks[r, q1], blocks[r1, q], blocks[r1, q1]
            out[2 * r, 2 * q] = a
            out[2 * r, 2 * q + 1] = min(a, bq)
            out[2 * r + 1, 2 * q] = min(a, c)
            out[2 * r + 1, 2 * q + 1] = min(min(a, bq), min(c, d))


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def returns(depth: Any, max_range: Any, rows: Any, cols: Any, surface: Any) -> int:
    """One pass over a float32 frame (H, W): the pixels with a return (finite, > 0, <= ``max_range``)
    into ``rows``/``cols`` in row-major order (``np.nonzero``'s), and ``surface`` (H, W) = the return
    or ``max_range``; returns how many."""
    n = 0
    zero = np.float32(0.0)
    for v in range(depth.shape[0]):
        for u in range(depth.shape[1]):
            z = depth[v, u]
            if np.isfinite(z) and z > zero and z <= max_range:
                rows[n], cols[n] = v, u
                n += 1
                surface[v, u] = z
            else:
                surface[v, u] = max_range
    return n
