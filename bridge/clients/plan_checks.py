"""What the plan client trusts: replies from the planner it is bound to, within the limits it sent.

Any peer can declare a queryable on ``robot/{id}/plan`` and answer; zenoh's default consolidation
then keeps one reply, not necessarily the planner's. So the client asks every queryable
(``QueryTarget.ALL``, no consolidation) and keeps only a reply whose ``replier_id`` is the zid of its
planner, learnt from that planner's status (``status/planner/{node_id}``, which carries ``zid``; a
restarted planner has a new zid and the client follows it). A reply that moves the robot beyond
``v_max*dt`` or turns it beyond ``omega_max*dt`` without being flagged degraded is refused too.
"""

from __future__ import annotations

import json
import logging
import threading
from typing import TYPE_CHECKING, Any

import numpy as np

from bridge.wire.keys import Keys

if TYPE_CHECKING:
    import zenoh

    from planner import PlanRequest, PlanResult

log = logging.getLogger(__name__)


class PlannerBinding:
    """The zid of one planner node (``node_id``, or the first planner whose status arrives)."""

    def __init__(self, session: zenoh.Session, keys: Keys, node_id: str | None = None) -> None:
        self.node_id = node_id
        self._zid: str | None = None
        self._cond = threading.Condition()
        self._sub = session.declare_subscriber(keys.status("planner", node_id or "*"), self._on_status)

    def _on_status(self, sample: Any) -> None:  # zenoh thread: parse a few fields, record, notify
        try:
            doc = json.loads(sample.payload.to_bytes())
            node_id, zid = str(doc["node_id"]), str(doc["zid"])
        except (ValueError, KeyError, TypeError):
            return
        with self._cond:
            if self.node_id is None:
                self.node_id = node_id
            if node_id == self.node_id and zid != self._zid:
                if self._zid is not None:
                    log.warning("plan client: planner %s is now session %s (was %s)", node_id, zid, self._zid)
                self._zid = zid
            self._cond.notify_all()

    @property
    def zid(self) -> str | None:
        with self._cond:
            return self._zid

    def wait(self, timeout_s: float) -> str | None:
        """The bound zid, waiting up to ``timeout_s`` for the planner's first status."""
        with self._cond:
            self._cond.wait_for(lambda: self._zid is not None, timeout=timeout_s)
            return self._zid

    def wait_change(self, zid: str, timeout_s: float) -> str | None:
        """The bound zid once it differs from ``zid`` (a restarted planner), or None after ``timeout_s``."""
        with self._cond:
            changed = self._cond.wait_for(lambda: self._zid not in (None, zid), timeout=timeout_s)
            return self._zid if changed else None

    def close(self) -> None:
        self._sub.undeclare()


def out_of_reach(result: PlanResult, request: PlanRequest) -> str | None:
    """Why ``result`` breaks the limits of ``request`` (None when within them, or flagged degraded).

    The planner's own check (``planner.reachability``, its slack): a reply's floats cross the wire
    exactly, so a candidate the planner found reachable passes here too."""
    if result.degraded:
        return None
    from planner.reachability import BOUNDARY_SLACK, travel, within_reach

    x, y, yaw = (float(v) for v in result.best.base_pose)
    rx, ry, ryaw = (float(v) for v in request.robot_pose)
    v_max, w_max = (float(v) for v in request.limits)
    dists, turns = travel(np.array([[x, y]]), np.array([yaw]), (rx, ry, ryaw))
    dist, turn = float(dists[0]), float(turns[0])
    if not (np.isfinite(dist) and np.isfinite(turn)):
        return f"pose ({x}, {y}, {yaw}) is not finite"
    if within_reach((rx, ry, ryaw), (x, y, yaw), v_max, w_max, request.dt_s):
        return None
    if dist > v_max * request.dt_s + BOUNDARY_SLACK:
        return f"pose ({x:.3g}, {y:.3g}) is {dist:.3g} m away, the limit is {v_max * request.dt_s:.3g} m"
    return f"a turn of {turn:.3g} rad, the limit is {w_max * request.dt_s:.3g} rad"
