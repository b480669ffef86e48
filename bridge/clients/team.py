"""The team port of ``sim.team_episode`` over Zenoh: every robot its own participant.

Each robot has its own session (``sessions[i]``) and its own ``ZenohPlannerPort``: its frames on its
own depth key, naming the episode's target (so a planner with ``maps = "target"`` fuses them into one
map), and its own plan query. Coordinated requests name the team, so each robot's query is one part of
a joint step: the queries go out at once (a thread per robot) and the planner answers them together;
independent requests are queried one after the other, in the robots' order.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from bridge.clients.planner import ZenohPlannerPort
from bridge.errors import BridgeError

if TYPE_CHECKING:
    from bridge.wire.keys import Keys
    from mapping import DepthFrame
    from planner import PlanRequest, PlanResult


class ZenohTeamPort:
    """``TeamPort`` (``sim.team_episode``) over one session per robot; ``port_options`` go to every
    robot's ``ZenohPlannerPort``."""

    def __init__(self, sessions: Sequence[Any], keys: Keys, **port_options: Any) -> None:
        if not sessions:
            raise BridgeError("a team port needs one session per robot")
        self.sessions = list(sessions)
        self.keys = keys
        self.port_options = port_options
        self.ports: dict[str, ZenohPlannerPort] = {}  # this episode's, by robot id
        self._by_session: list[ZenohPlannerPort | None] = [None] * len(self.sessions)  # kept across episodes

    def start_episode(self, episode_id: str, robot_ids: tuple[str, ...]) -> None:
        if len(robot_ids) > len(self.sessions):
            raise BridgeError(f"{len(robot_ids)} robots but {len(self.sessions)} sessions")
        target = episode_id if len(robot_ids) > 1 else None  # one robot: today's keys and map
        self.ports = {}
        for i, robot_id in enumerate(robot_ids):
            port = self._by_session[i]
            if port is None:
                port = self._by_session[i] = ZenohPlannerPort(
                    self.sessions[i], self.keys, robot_id, **self.port_options
                )
            port.target_id = target
            port.start_episode(robot_id)
            self.ports[robot_id] = port

    def integrate(self, robot_id: str, frame: DepthFrame) -> Any:
        return self.ports[robot_id].integrate(frame)

    def plan(self, requests: dict[str, PlanRequest]) -> dict[str, PlanResult]:
        """Every robot's plan of one step (joint requests at once, others in turn)."""
        if not any(q.team for q in requests.values()):
            return {r: self.ports[r].plan(q) for r, q in requests.items()}
        out: dict[str, Any] = {}
        errors: dict[str, BaseException] = {}

        def one(robot_id: str) -> None:
            try:
                out[robot_id] = self.ports[robot_id].plan(requests[robot_id])
            except BaseException as exc:  # re-raised in the caller's thread
                errors[robot_id] = exc

        threads = [threading.Thread(target=one, args=(r,), daemon=True) for r in requests]
        for th in threads:
            th.start()
        for th in threads:
            th.join()  # each port's own timeouts and retries bound the wait
        if errors:
            robot_id, exc = next(iter(errors.items()))
            raise BridgeError(f"plan of robot {robot_id} failed: {exc}") from exc
        return {r: out[r] for r in requests}

    def close(self) -> None:
        for port in self._by_session:
            if port is not None:
                port.close()
        self._by_session = [None] * len(self.sessions)
        self.ports = {}
