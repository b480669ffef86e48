"""Object-state estimation: WNOA GP motion prior, Gaussian beliefs, fixed-lag smoother backends.

Pure core: never imports zenoh, pybullet, bridge or sim.
"""

from estimator.belief import Belief
from estimator.errors import (
    ConfigError,
    EstimatorError,
    InvalidMeasurementError,
    NotInitializedError,
    TimeOrderError,
)
from estimator.motion import process_noise, propagate, transition

__all__ = [
    "Belief",
    "ConfigError",
    "EstimatorError",
    "InvalidMeasurementError",
    "NotInitializedError",
    "TimeOrderError",
    "process_noise",
    "propagate",
    "transition",
]
