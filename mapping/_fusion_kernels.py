"""The numba kernels of ``mapping.fusion_kernels`` (imported only through it, so numba loads lazily).

Module-level functions: numba caches compiled code on disk only for those.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit  # type: ignore[import-not-found,import-untyped,unused-ignore]


@njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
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
    count = 0
    for i in range(nx):
        for j in range(ny):
            zij = fz[0, i] + fz[1, j]
            if not zij + zmax_k > zmin:  # rounding is monotone: no z of this line passes the floor
                continue
            uij = fu[0, i] + fu[1, j]
            vij = fv[0, i] + fv[1, j]
            for k in range(nz):
                z = zij + fz[2, k]
                if not z > zmin:
                    continue
                u = (uij + fu[2, k]) / z
                if not (u >= ulo and u < uhi):
                    continue
                v = (vij + fv[2, k]) / z
                if not (v >= vlo and v < vhi):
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
