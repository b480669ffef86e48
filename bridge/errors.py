"""The one exception base of the bridge package and its specific kinds.

Every rejection of wire input carries ``reason``: a short stable slug (``"not_json"``,
``"missing_field"``, ``"non_finite"``, ...) that nodes use as a status-counter name, plus a one-line
human message.
"""

from __future__ import annotations


class BridgeError(Exception):
    """Base of every error raised by ``bridge``."""


class CodecError(BridgeError, ValueError):
    """A payload (or key expression) that does not fit the wire contract.

    ``reason`` is a stable slug for counters; ``str(exc)`` is a one-line explanation.
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(f"{reason}: {message}")
        self.reason = reason


class RemoteError(BridgeError):
    """A service answered with an error payload instead of a result (``reason`` as sent by it)."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class PlanRemoteError(RemoteError):
    """The planner service replied to a plan query with an error payload."""


class SessionError(BridgeError):
    """A zenoh session that cannot be opened (endpoint in use, no router reachable in client mode)."""


class SettingsError(BridgeError, ValueError):
    """Bad Zenoh settings (unknown mode, malformed endpoint, bad number)."""


class BridgeTimeoutError(BridgeError, TimeoutError):
    """A service did not answer in time."""


class EstimatorTimeoutError(BridgeTimeoutError):
    """No belief came back for a measurement."""


class PlanTimeoutError(BridgeTimeoutError):
    """The plan query had no answer after every retry."""
