"""Object-state estimation: WNOA GP motion prior, Gaussian beliefs, fixed-lag smoother backends.

Pure core: never imports zenoh, pybullet, bridge or sim. ``make_smoother`` builds a smoother; the GTSAM
backends import ``gtsam`` only when one is constructed, so importing this package never loads it.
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
    "make_smoother",
    "process_noise",
    "propagate",
    "transition",
]
