"""The one exception base of the sim package."""

from __future__ import annotations


class SimError(Exception):
    """Base of every error raised by ``sim``."""


class TargetError(SimError, ValueError):
    """A target name or path that cannot be resolved, or a mesh that cannot be read or normalised."""


class SimConfigError(SimError, ValueError):
    """A bad simulation, trajectory, episode or experiment parameter (one line, names the field)."""
