"""Object-state estimation: WNOA GP motion prior, Gaussian beliefs, fixed-lag smoother backends.

Pure core: never imports zenoh, pybullet, bridge or sim. ``make_smoother`` builds a smoother; the GTSAM
backends import ``gtsam`` only when one is constructed, so importing this package never loads it.

The model (docs/estimator-model.md):

- State ``[px, py, vx, vy]`` under the paper's WNOA prior (``q_c``); position fixes measure
  ``[px, py]``. With no pose measurement this is exactly the paper's estimator, and the heading is the
  nominal heading from velocity (kept below ``min_speed_mps``).
- The first pose measurement (``Smoother.update_pose``: scan-to-map registration of a depth frame)
  augments the state with the heading ``theta`` and yaw rate ``omega`` (a 1-D WNOA process, ``q_yaw``)
  and the anchor ``b = (bx, by, btheta)``: the world-frame offset of the map frame (fixed when the first
  frame was fused, with that pose's error) from the object frame, a slow random walk (``q_anchor``,
  ``q_anchor_yaw``; non-zero because a body-fixed offset turns with the object) with a zero-mean prior
  (``anchor_sigma_xy_m``, ``anchor_sigma_yaw_rad``). A pose measures ``[px + bx, py + by, theta +
  btheta]`` (yaw unwrapped against the prediction): registrations keep the map sharp, fixes keep pulling
  the object (and through the registrations the anchor) to the true frame. All linear: the GTSAM
  backends equal the ``kalman`` reference.
- A measurement inside the window arrives in any order and is inserted at its own time (the result
  equals in-order arrival); older than the window it is refused as ``too_old`` (``TooOldError``).
"""

from estimator.belief import Belief
from estimator.errors import (
    ConfigError,
    EstimatorError,
    InvalidMeasurementError,
    NotInitializedError,
    TimeOrderError,
    TooOldError,
)
from estimator.motion import process_noise, propagate, transition
from estimator.smoother import BACKENDS, Smoother, SmootherConfig, make_smoother

__all__ = [
    "BACKENDS",
    "Belief",
    "ConfigError",
    "EstimatorError",
    "InvalidMeasurementError",
    "NotInitializedError",
    "Smoother",
    "SmootherConfig",
    "TimeOrderError",
    "TooOldError",
    "make_smoother",
    "process_noise",
    "propagate",
    "transition",
]
