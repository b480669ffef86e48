"""The free-space carve of one depth frame: which voxel centres lie in front of the observed surface.

The surface depth at a pixel is the minimum over its 3x3 neighbourhood (exact rule, pixel block b = 1)
or over the b x b pixel blocks covering that neighbourhood (pooled rule, b > 1); see
``mapping.fusion.frame_evidence`` for the rule. Two implementations give the same voxels, bit for bit:

* compiled (``mapping.fusion_kernels``): one pass over the grid that skips lines of voxels wholly
  behind the camera and, from ``VoxelMap.integrate``, updates the log-odds in the same pass (no index
  arrays of the ~90k seen-through voxels, no whole-grid temporaries);
* numpy (the fallback): every voxel centre projected as whole-grid float32 arrays.

Both sum the per-axis float32 terms of u z, v z and z in the same order ((x_i + y_j) + z_k) and compare
with the float32 images of the same constants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping import fusion_kernels
from mapping.geometry import invert_T


def valid_depth_mask(depth: np.ndarray, max_range_m: float = np.inf) -> np.ndarray:
    """Pixels (H, W) with a return: finite, > 0 and <= ``max_range_m``."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0.0) & (depth <= max_range_m)


def _min_filter3(img: np.ndarray) -> np.ndarray:
    """3x3 minimum filter (H, W), edges replicated; no Python loop over pixels."""
    p = np.pad(img, 1, mode="edge")
    h, w = img.shape
    out = p[1 : h + 1, 1 : w + 1].copy()
    for dv in range(3):
        for du in range(3):
            np.minimum(out, p[dv : dv + h, du : du + w], out=out)
    return out


def _block_min(depth: np.ndarray, max_range_m: float, b: int) -> np.ndarray:
    """Surface depth pooled over b x b pixel blocks (ceil(H / b), ceil(W / b)), float32: the minimum
    return of each block, capped at ``max_range_m``, or ``max_range_m`` when the block has none.

    The min runs on the float bits minus one, as uint32: for the non-negative floats that is the
    float order, and 0 (like -0.0, -inf and NaN) becomes larger than every return, so no-return
    pixels drop out without a masking pass. Whole-row slices first (contiguous), then columns on the
    b-times smaller result.
    """
    h, w = depth.shape
    ph, pw = -h % b, -w % b
    if ph or pw:
        depth = np.pad(depth, ((0, ph), (0, pw)), mode="edge")
    bits = np.ascontiguousarray(depth, dtype=np.float32).view(np.uint32)
    one = np.uint32(1)
    rows = bits[0::b] - one
    for i in range(1, b):
        np.minimum(rows, bits[i::b] - one, out=rows)
    out = rows[:, 0::b].copy()
    for i in range(1, b):
        np.minimum(out, rows[:, i::b], out=out)
    pooled = (out + one).view(np.float32)
    r = np.float32(max_range_m)
    with np.errstate(invalid="ignore"):
        return np.where(pooled > 0.0, np.fmin(pooled, r), r)


def _pair_index(n_pixels: int, b: int) -> np.ndarray:
    """Per pixel index p (n_pixels,): 2j when p - 1 and p + 1 (clipped) lie in block j, else 2j + 1
    (they straddle blocks j and j + 1); indexes the output of ``_pair_min``."""
    p = np.arange(n_pixels)
    lo, hi = np.maximum(p - 1, 0) // b, np.minimum(p + 1, n_pixels - 1) // b
    return 2 * lo + (hi > lo)


def _pair_min(a: np.ndarray, axis: int) -> np.ndarray:
    """Along ``axis`` (n -> 2n): entry 2j = a[j], entry 2j + 1 = min(a[j], a[j + 1]) (a[n] := a[n - 1])."""
    a = np.moveaxis(a, axis, -1)
    out = np.empty((*a.shape[:-1], 2 * a.shape[-1]), dtype=a.dtype)
    out[..., 0::2] = a
    out[..., 1:-1:2] = np.minimum(a[..., :-1], a[..., 1:])
    out[..., -1] = a[..., -1]
    return np.moveaxis(out, -1, axis)


def _pooled_surface_at(
    depth: np.ndarray, max_range_m: float, b: int, pu: np.ndarray, pv: np.ndarray
) -> np.ndarray:
    """Per pixel (pu, pv) (n,): the minimum pooled surface over the blocks covering its 3x3
    neighbourhood (b >= 2, so at most 2 x 2 blocks): a superset of the exact path's 3x3 minimum, so
    it never carves more. All 2 x 2 combinations are tabulated once; each voxel is one gather."""
    h, w = depth.shape
    table = np.ascontiguousarray(_pair_min(_pair_min(_block_min(depth, max_range_m, b), 0), 1))
    return table.ravel()[_pair_index(h, b)[pv] * table.shape[1] + _pair_index(w, b)[pu]]


def _exact_surface(depth: np.ndarray, max_range_m: float) -> np.ndarray:
    """Surface depth (H, W) float32 of the exact rule: the return, or ``max_range_m`` where there is
    none or it lies beyond range, then the 3x3 minimum."""
    surface = np.where(valid_depth_mask(depth, max_range_m), depth, max_range_m).astype(np.float32)
    return _min_filter3(surface)  # nine whole-image minima: faster than a compiled per-pixel loop


def _pooled_table(depth: np.ndarray, max_range_m: float, b: int) -> np.ndarray:
    """The block-pair minima (2 ceil(H / b), 2 ceil(W / b)) float32 that ``_pooled_surface_at`` gathers."""
    kernels = fusion_kernels.get()
    if kernels is None:
        return np.ascontiguousarray(_pair_min(_pair_min(_block_min(depth, max_range_m, b), 0), 1))
    out = np.empty((2 * (-(-depth.shape[0] // b)), 2 * (-(-depth.shape[1] // b))), dtype=np.float32)
    kernels["pooled_table"](depth, np.float32(max_range_m), b, out)
    return out


@dataclass(frozen=True, eq=False)
class CarveSetup:
    """One frame's carve inputs: per-axis float32 terms (3, n_max) of u z, v z and z, the float32
    bounds [z floor, u lo, u hi, v lo, v hi], the surface table (R, S) float32 with its row and column
    index per pixel, the grid shape and the float32 margin (m)."""

    terms: tuple[np.ndarray, np.ndarray, np.ndarray]
    limits: np.ndarray
    surface: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    shape: tuple[int, int, int]
    margin: np.float32


def carve_setup(
    depth: np.ndarray,
    K: np.ndarray,
    T_obj_cam: np.ndarray,
    origin_key: np.ndarray,
    resolution: float,
    shape: tuple[int, int, int],
    max_range_m: float,
    b: int,
    surface_margin_m: float,
    returns_or_range: np.ndarray | None = None,
) -> CarveSetup:
    """The carve inputs of a checked float32 frame (H, W) with pixel block ``b`` (1: exact rule).

    ``returns_or_range`` (H, W): the frame's returns with ``max_range_m`` elsewhere, when already
    computed (``fusion.frame_hits``); NaN in its first element means it was not."""
    h, w = depth.shape
    P = K @ invert_T(T_obj_cam)[:3, :]  # (3, 4): [u z, v z, z] of an object-frame point
    axes = [(k + np.arange(n) + 0.5) * resolution for k, n in zip(origin_key, shape, strict=True)]
    n = max(shape)
    terms = []
    for coeffs in P:  # the float32 terms _grid_field broadcasts, one row per axis
        t = np.zeros((3, n), dtype=np.float32)
        for a in range(3):
            t[a, : shape[a]] = coeffs[a] * axes[a] + coeffs[3] if a == 2 else coeffs[a] * axes[a]
        terms.append(t)
    if b == 1:
        if returns_or_range is not None and not np.isnan(returns_or_range.flat[0]):
            surface = _min_filter3(returns_or_range)
        else:
            surface = _exact_surface(depth, max_range_m)
        rows, cols = np.arange(h), np.arange(w)
    else:
        surface = _pooled_table(depth, max_range_m, b)
        rows, cols = _pair_index(h, b), _pair_index(w, b)
    # Pixel = round(u*), round(v*): in the image iff -0.5 <= u* < W - 0.5 (same for v*); NumPy compares
    # a float32 array with the float32 image of a Python float
    limits = np.array([1e-6, -0.5, w - 0.5, -0.5, h - 0.5], dtype=np.float32)
    return CarveSetup(
        (terms[0], terms[1], terms[2]), limits, surface, rows, cols, shape, np.float32(surface_margin_m)
    )


def _carve_numpy(s: CarveSetup, hit_mask: np.ndarray) -> np.ndarray:
    """Flat indices of the seen-through voxels, every centre projected as whole-grid float32 arrays."""
    nx, ny, nz = s.shape
    tu, tv, tz = s.terms
    z = ((tz[0, :nx, None, None] + tz[1, None, :ny, None]) + tz[2, None, None, :nz]).ravel()
    with np.errstate(divide="ignore", invalid="ignore"):
        u = ((tu[0, :nx, None, None] + tu[1, None, :ny, None]) + tu[2, None, None, :nz]).ravel() / z
        v = ((tv[0, :nx, None, None] + tv[1, None, :ny, None]) + tv[2, None, None, :nz]).ravel() / z
        lim = s.limits
        in_img = (z > lim[0]) & (u >= lim[1]) & (u < lim[2]) & (v >= lim[3]) & (v < lim[4])
    cand = np.flatnonzero(in_img)
    pu, pv = (u[cand] + np.float32(0.5)).astype(np.int64), (v[cand] + np.float32(0.5)).astype(np.int64)
    miss = cand[z[cand] < s.surface[s.rows[pv], s.cols[pu]] - s.margin]
    return miss[~hit_mask[miss]]


_EMPTY_F32 = np.zeros(0, dtype=np.float32)


def carve_misses(s: CarveSetup, hit_mask: np.ndarray) -> np.ndarray:
    """Flat indices (M,) in C order of the voxels seen through, excluding ``hit_mask`` (N,) bool ones."""
    kernels = fusion_kernels.get()
    if kernels is None:
        return _carve_numpy(s, hit_mask)
    out = np.empty(hit_mask.size, dtype=np.int64)
    count = kernels["carve"](
        *s.terms, s.limits, s.surface, s.rows, s.cols, hit_mask.reshape(s.shape), s.margin,
        out, _EMPTY_F32, np.zeros(0, bool), np.zeros(0, np.uint8), _EMPTY_F32, np.zeros(2, np.int64),
    )  # fmt: skip
    return out[:count]


def carve_into(
    s: CarveSetup,
    hit_mask: np.ndarray,
    log_odds: np.ndarray,
    observed: np.ndarray,
    labels: np.ndarray,
    miss_step: float,
    log_odds_min: float,
) -> tuple[int, int, int] | None:
    """Apply one frame's misses to a map's flat float32 ``log_odds``, ``observed`` and uint8 ``labels``
    in the carve pass itself: (seen through, newly free, newly occupied), or None without the compiled
    kernel (then nothing changed: use ``carve_misses``)."""
    kernels = fusion_kernels.get()
    if kernels is None:
        return None
    counts = np.zeros(2, dtype=np.int64)
    steps = np.array([miss_step, log_odds_min], dtype=np.float32)
    n = kernels["carve"](
        *s.terms, s.limits, s.surface, s.rows, s.cols, hit_mask.reshape(s.shape), s.margin,
        np.zeros(0, np.int64), log_odds, observed, labels, steps, counts,
    )  # fmt: skip
    return int(n), int(counts[0]), int(counts[1])
