"""The one exception base of the estimator package and its specific kinds.

Every rejection carries a one-line reason; callers (the Zenoh node, the episode loop) count
rejections by exception class name or by its ``reason`` slug, so keep one class per kind of bad input.
"""

from __future__ import annotations


class EstimatorError(Exception):
    """Base of every error raised by ``estimator``."""

    reason = "estimator_error"


class InvalidMeasurementError(EstimatorError, ValueError):
    """A measurement that is NaN/inf, of the wrong shape, or with a non-positive sigma."""

    reason = "invalid_measurement"


class TimeOrderError(EstimatorError, ValueError):
    """A query time older than the latest accepted measurement (predictions never run backwards)."""

    reason = "time_order"


class TooOldError(TimeOrderError):
    """A measurement older than the smoother's window (its oldest kept state): it cannot be inserted."""

    reason = "too_old"


class NotInitializedError(EstimatorError, RuntimeError):
    """A query (or a pose measurement) before the first position fix."""

    reason = "not_initialized"


class ConfigError(EstimatorError, ValueError):
    """An unknown backend name or a bad parameter value."""

    reason = "config"
