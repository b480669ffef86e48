"""The one exception base of the mapping package."""

from __future__ import annotations


class MappingError(Exception):
    """Base of every error raised by ``mapping``."""


class InvalidInputError(MappingError, ValueError):
    """Wrong shapes, a non-rigid transform, bad intrinsics, or a non-positive resolution."""
