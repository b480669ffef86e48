"""The fit-quality threshold of the registration gate, derived from the sensor and the map.

A correct alignment leaves, per source point, the residual of a surface sample against the map's
voxel-mean plane: the depth noise of the sample (at most ``sigma_d``: a source cell is the mean of at
least one return) and the error of the plane model of a curved surface inside one voxel. For a patch of
curvature ``1/R`` the plane through the voxel mean misses a point at tangential distance ``t`` by about
``t^2 / (2R)``; with ``t`` uniform over a disc of radius ``v/2`` its RMS is ``v^2 / (8 sqrt(3) R)``. The
tightest curvature a voxel surface represents is ``R = v``, so the model error is at most
``v / (8 sqrt(3))`` (2.2 mm at 3 cm voxels). The bound on a correct fit's inlier RMSE is then
``sqrt(sigma_d^2 + (v / (8 sqrt(3)))^2)``. A fit in a wrong minimum leaves residuals spread over the
finest stage's Tukey window ``[-k, k]``: RMSE about ``k / sqrt(3)`` (5.8 mm at k = 1 cm). A bound at or
above that level cannot tell the two apart, which ``derived_max_inlier_rmse_m`` reports.
"""

from __future__ import annotations

import logging
import math
from functools import lru_cache

from mapping.errors import InvalidInputError

log = logging.getLogger(__name__)


def voxel_model_rmse_m(voxel_m: float) -> float:
    """RMS error (m) of the voxel-mean plane model of a surface curved at radius ``voxel_m``."""
    return voxel_m / (8.0 * math.sqrt(3.0))


def wrong_fit_rmse_m(finest_distance_m: float, tukey_ratio: float) -> float:
    """Inlier RMSE (m) of residuals spread evenly over the finest stage's Tukey window."""
    return tukey_ratio * finest_distance_m / math.sqrt(3.0)


@lru_cache(maxsize=32)  # one warning per configuration, not one per frame
def derived_max_inlier_rmse_m(
    depth_sigma_m: float, voxel_m: float, finest_distance_m: float, tukey_ratio: float
) -> float:
    """Inlier-RMSE bound (m) of a correct fit: ``sqrt(depth_sigma_m^2 + voxel_model_rmse_m(voxel_m)^2)``.

    Logs a warning when it reaches the wrong-fit level (the finest stage is then too narrow for the
    sensor's noise and ``poor_fit`` stops separating wrong minima)."""
    for name, v in (("depth_sigma_m", depth_sigma_m), ("voxel_m", voxel_m)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v >= 0):
            raise InvalidInputError(f"{name}: expected a finite number >= 0, got {v!r}")
    bound = math.hypot(float(depth_sigma_m), voxel_model_rmse_m(float(voxel_m)))
    wrong = wrong_fit_rmse_m(finest_distance_m, tukey_ratio)
    if bound >= wrong:
        log.warning(
            "registration: derived RMSE bound %.1f mm reaches the wrong-fit level %.1f mm; "
            "poor_fit cannot separate wrong minima at this depth noise",
            1e3 * bound,
            1e3 * wrong,
        )
    return bound
