"""The one exception base of the planner package and its specific kinds.

Every rejection carries a one-line reason. ``ConfigError`` and ``InvalidInputError`` are also
``ValueError`` so the strict TOML loader (``mua_config.from_mapping``) reports them as config errors.
"""

from __future__ import annotations


class PlannerError(Exception):
    """Base of every error raised by ``planner``."""


class ConfigError(PlannerError, ValueError):
    """A planner parameter out of range or of the wrong kind (names the field)."""


class InvalidInputError(PlannerError, ValueError):
    """Bad arguments to a planning call: wrong shapes, non-finite poses, non-positive limits or dt."""
