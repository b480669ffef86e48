"""The planner's view of the estimator: alive only with a liveliness token AND recent traffic from it.

A token alone proves nothing (any peer can declare one, and a frozen process keeps its token until its
lease ends); so the estimator counts as alive while at least one ``alive/estimator/*`` token is
declared and something the estimator sends (its status, which it publishes every second, a belief, a
``belief/at`` answer) arrived within ``silence_s``. Plain state, no Zenoh: the planner node feeds it
from its own loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class EstimatorWatch:
    """Tokens seen and the time of the last evidence (monotonic seconds)."""

    silence_s: float = 3.0
    tokens: set[str] = field(default_factory=set)
    last_evidence: float = -math.inf
    _alive: bool = False

    def token(self, key: str, present: bool) -> None:
        """A liveliness token appeared (``present``) or went away."""
        if present:
            self.tokens.add(key)
        else:
            self.tokens.discard(key)

    def evidence(self, now: float) -> None:
        """Something from the estimator arrived at ``now``."""
        self.last_evidence = max(self.last_evidence, now)

    def alive_at(self, now: float) -> bool:
        return bool(self.tokens) and now - self.last_evidence <= self.silence_s

    @property
    def alive(self) -> bool:
        """The state as of the last ``update`` (what status and plans report)."""
        return self._alive

    def update(self, now: float) -> str | None:
        """Re-evaluate at ``now``: ``"lost"`` or ``"up"`` on a change, else None."""
        alive = self.alive_at(now)
        if alive == self._alive:
            return None
        self._alive = alive
        return "up" if alive else "lost"

    def why_not(self, now: float) -> str:
        """Why the estimator does not count as alive (for the log line)."""
        if not self.tokens:
            return "no liveliness token"
        silent = now - self.last_evidence
        if math.isinf(silent):
            return "a liveliness token but nothing else from it yet"
        return f"a liveliness token but nothing from it for {silent:.1f} s"
