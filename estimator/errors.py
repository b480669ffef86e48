"""The one exception base of the estimator package and its specific kinds.

Every rejection carries a one-line reason; callers (the Zenoh node, the episode loop) count
rejections by exception class name, so keep one class per kind of bad input.
"""

from __future__ import annotations


class EstimatorError(Exception):
    """Base of every error raised by ``estimator``."""


class InvalidMeasurementError(EstimatorError, ValueError):
    """A measurement that is NaN/inf, of the wrong shape, or with a non-positive sigma."""


class TimeOrderError(EstimatorError, ValueError):
    """A measurement or query time older than the latest accepted measurement."""


class NotInitializedError(EstimatorError, RuntimeError):
    """A query before the first measurement."""


class ConfigError(EstimatorError, ValueError):
    """An unknown backend name or a bad parameter value."""
