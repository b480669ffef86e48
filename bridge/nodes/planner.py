"""``mua-nbv planner``: the planner service.

Inputs (docs/wire.md): depth frames on ``robot/*/depth``, beliefs on ``target/*/belief``, plan queries
on ``robot/*/plan``, and the estimator's liveliness token. One ``PlanningSession`` per robot id (a new
id is a fresh map; the simulator uses a fresh id per episode).

Zenoh callbacks only put what they receive on one queue; a single loop owned by ``run`` does all the
work, in arrival order, so frames are fused in the order they were sent and a plan sees every frame
published before it. The plan query's attachment ``frames=<n>`` says how many frames the client sent
for this robot; the plan waits (bounded) until that many were handled, which makes the result
independent of network timing.

Each frame is fused in the object frame estimated at the frame's time: the belief with exactly that
``t`` from the belief stream, else a ``belief/at?t=`` query; while neither is available the frame
waits (bounded). A plan asks ``belief/at`` for the planning and the execution time. Those queries
never block the loop (``bridge.nodes.belief_queries``): their answers come back through the same
queue, and the frame or plan waiting for one goes ahead when it arrives, or degraded at its timeout.
When the estimator is lost (liveliness) plans are answered from the last belief propagated to the
planning / execution time, flagged ``degraded`` with the reason; when it is back the node returns to
normal by itself.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError
from bridge.nodes.belief_queries import BeliefQueries, Replies
from bridge.nodes.counters import Counters
from bridge.nodes.planner_plans import PlanHandling
from bridge.nodes.planner_state import (
    BeliefCache,
    PendingFrame,
    PendingPlan,
    PlannerNodeConfig,
    RobotState,
)
from bridge.nodes.session import ZenohSettings, listening, open_session

if TYPE_CHECKING:
    import zenoh

    from mapping import MapConfig
    from planner import PlannerConfig

log = logging.getLogger(__name__)


@dataclass
class _Event:
    kind: str  # "depth" | "belief" | "plan" | "alive" | "belief_at"
    item: Any
    t_rx: float = field(default_factory=time.monotonic)


class PlannerNode(PlanHandling):
    """The planner service. ``run(stop_event)`` blocks until the event is set."""

    def __init__(
        self,
        settings: ZenohSettings,
        map_config: MapConfig | None = None,
        planner_config: PlannerConfig | None = None,
        node_config: PlannerNodeConfig | None = None,
        node_id: str = "p0",
    ) -> None:
        from mapping import MapConfig
        from planner import PlannerConfig

        self.settings = settings
        self.keys = settings.keys
        self.map_config = map_config or MapConfig()
        self.planner_config = planner_config or PlannerConfig()
        self.cfg = node_config or PlannerNodeConfig()
        self.node_id = node_id
        self.keys.alive("planner", node_id)  # a node id that is not one key chunk fails here, not in run()
        self.counters = Counters("planner", node_id)
        self._events: queue.Queue[_Event] = queue.Queue()
        self._robots: OrderedDict[str, RobotState] = OrderedDict()
        self._beliefs = BeliefCache()
        self._estimators: set[str] = set()
        self._pending_plans: list[PendingPlan] = []
        self._session: zenoh.Session | None = None
        self._status_due = False
        self._queries = BeliefQueries(
            self.keys, self.cfg.belief_query_timeout_s, self.counters, self._on_query_done
        )

    def _on_query_done(self, qid: int, replies: Replies) -> None:  # zenoh thread: hand over only
        self._events.put(_Event("belief_at", (qid, replies)))

    # -- lifecycle -----------------------------------------------------------------------------------
    def run(self, stop_event: threading.Event) -> None:
        k = self.keys
        with open_session(self.settings) as session:
            self._session = session
            put = self._events.put
            subs = [
                session.declare_subscriber(k.depth("*"), lambda s: put(_Event("depth", s))),
                session.declare_subscriber(k.belief("*"), lambda s: put(_Event("belief", s))),
                session.liveliness().declare_subscriber(
                    k.alive("estimator", "*"), lambda s: put(_Event("alive", s)), history=True
                ),
            ]
            queryable = session.declare_queryable(k.plan("*"), lambda q: put(_Event("plan", q)))
            self._await_estimator(stop_event)
            token = session.liveliness().declare_token(k.alive("planner", self.node_id))
            status_pub = session.declare_publisher(k.status("planner", self.node_id))
            log.info("planner %s up (prefix %s)", self.node_id, self.settings.prefix)
            next_status = 0.0
            try:
                while not stop_event.is_set():
                    try:
                        ev = self._events.get(timeout=0.05)
                    except queue.Empty:
                        ev = None
                    if ev is not None:
                        self._dispatch(ev)
                    self._service_pending()
                    now = time.monotonic()
                    if now >= next_status or self._status_due:
                        self._status_due = False
                        status_pub.put(self.status_json(), encoding="application/json")
                        next_status = now + self.cfg.status_period_s
            finally:
                # Unanswered queries are finished with an error, so no client waits for its timeout.
                for p in self._pending_plans:
                    self._reply_error(p.query, "planner shutting down")
                self._pending_plans.clear()
                while True:
                    try:
                        ev = self._events.get_nowait()
                    except queue.Empty:
                        break
                    if ev.kind == "plan":
                        self._reply_error(ev.item, "planner shutting down")
                token.undeclare()
                queryable.undeclare()
                for s in subs:
                    s.undeclare()
                self._session = None
        log.info("planner %s stopped: %s", self.node_id, self.counters.as_dict())

    def _await_estimator(self, stop_event: threading.Event) -> None:
        """Before announcing ourselves, give the estimator's token ``startup_wait_s`` to arrive.

        Otherwise a simulator that sees both tokens could send its first plan before this node has
        heard of the estimator, and get a needlessly degraded plan. Without an estimator the node
        still starts (and plans degraded until one appears)."""
        deadline = time.monotonic() + self.cfg.startup_wait_s
        while not self.estimator_alive and not stop_event.is_set() and time.monotonic() < deadline:
            try:
                self._dispatch(self._events.get(timeout=0.05))
            except queue.Empty:
                pass
        if not self.estimator_alive:
            log.warning(
                "planner %s: no estimator after %.1f s; starting anyway (plans degraded until one appears)",
                self.node_id,
                self.cfg.startup_wait_s,
            )

    def status_json(self) -> bytes:
        """Status payload: counters, estimator liveliness, robots with their frame counts."""
        robots = {
            rid: {
                "frames_fused": r.frames_fused,
                "frames_handled": r.frames_handled,
                "pending": len(r.pending),
            }
            for rid, r in self._robots.items()
        }
        listen = listening(self._session) if self._session is not None else []
        return self.counters.to_json(estimator_alive=self.estimator_alive, robots=robots, listen=listen)

    # -- dispatch (all in the loop thread) -------------------------------------------------------------
    def _dispatch(self, ev: _Event) -> None:
        try:
            if ev.kind == "depth":
                self._on_depth(ev)
            elif ev.kind == "belief":
                self._on_belief(ev)
            elif ev.kind == "plan":
                self._on_plan(ev)
            elif ev.kind == "alive":
                self._on_alive(ev)
            elif ev.kind == "belief_at":
                self._queries.on_done(*ev.item)
        except Exception as exc:  # one bad input must never stop the service
            self.counters.incr(f"{ev.kind}.internal_error")
            log.exception("planner: unexpected error handling a %s input: %s", ev.kind, exc)
            if ev.kind == "plan":
                self._reply_error(ev.item, f"internal error: {type(exc).__name__}: {exc}")

    def _on_depth(self, ev: _Event) -> None:
        from bridge.wire.codecs import decode_depth

        sample = ev.item
        try:
            robot_id = self.keys.parse_robot(str(sample.key_expr))
            frame = decode_depth(sample.payload.to_bytes())
        except CodecError as exc:
            self._reject("depth", exc)
            return
        self.counters.incr("depth.received")
        robot = self._robot(robot_id)
        if len(robot.pending) >= self.cfg.max_pending_frames:
            dropped = robot.pending.pop(0)
            robot.frames_handled += 1
            self.counters.incr("depth.dropped_overflow")
            log.warning(
                "planner: robot %s has %d frames waiting; dropped the oldest (t=%r)",
                robot_id,
                self.cfg.max_pending_frames,
                dropped.frame.t_s,
            )
        robot.pending.append(PendingFrame(frame=frame, t_rx=ev.t_rx))

    def _on_belief(self, ev: _Event) -> None:
        from bridge.wire.codecs import decode_belief

        sample = ev.item
        try:
            target_id = self.keys.parse_target(str(sample.key_expr))
            msg = decode_belief(sample.payload.to_bytes())
        except CodecError as exc:
            self._reject("belief", exc)
            return
        if msg.target_id != target_id:
            self._reject(
                "belief", CodecError("bad_target", f"payload target {msg.target_id!r} != key {target_id!r}")
            )
            return
        self.counters.incr("belief.received")
        self._beliefs.add(target_id, msg.current)

    def _on_alive(self, ev: _Event) -> None:
        import zenoh

        key = str(ev.item.key_expr)
        was_alive = self.estimator_alive
        if ev.item.kind == zenoh.SampleKind.DELETE:
            self._estimators.discard(key)
        else:
            self._estimators.add(key)
        if was_alive != self.estimator_alive:
            self._status_due = True  # peers see the change now, not at the next period
        if was_alive and not self.estimator_alive:
            self.counters.incr("estimator_lost")
            log.warning("planner: estimator lost (%s); plans are degraded until it is back", key)
        elif not was_alive and self.estimator_alive:
            self.counters.incr("estimator_up")
            level = logging.WARNING if self.counters["estimator_lost"] else logging.INFO
            log.log(level, "planner: estimator available (%s)", key)

    # -- pending work ----------------------------------------------------------------------------------
    def _service_pending(self) -> None:
        now = time.monotonic()
        for robot_id, robot in list(self._robots.items()):
            self._advance_frames(robot_id, robot, now)
        still: list[PendingPlan] = []
        waiting: set[str] = set()  # robots with an earlier plan still waiting: plans answer in order
        for p in self._pending_plans:
            robot = self._robot(p.robot_id)
            if p.robot_id in waiting or not self._frames_ready(p, robot, now):
                waiting.add(p.robot_id)
                still.append(p)
                continue
            beliefs = self._plan_beliefs(p)
            if beliefs is None:  # the estimator's answers are on their way
                waiting.add(p.robot_id)
                still.append(p)
                continue
            self._answer_plan(p, robot, *beliefs)
        self._pending_plans = still

    def _advance_frames(self, robot_id: str, robot: RobotState, now: float) -> None:
        """Fuse waiting frames in order; a frame whose belief is not available yet blocks later ones.

        The belief at the frame's time: the stream's (exact ``t``), else the estimator's answer to
        ``belief/at?t=`` (what an in-process planner gets), else the last known belief predicted to
        that time (counted as ``depth.fused_predicted``). With no belief at all the frame waits,
        asking again every ``belief_retry_s``, and is dropped after ``frame_wait_s``.
        """
        target_id = self._target_of(robot_id)
        while robot.pending:
            pf = robot.pending[0]
            t = pf.frame.t_s
            belief = self._beliefs.exact(target_id, t)
            if belief is not None:
                self.counters.incr("depth.belief_from_stream")
                self._queries.forget(pf.query)
                pf.query = None
            predicted = False
            too_old = False
            if belief is None and pf.query is None and self.estimator_alive and now >= pf.next_query:
                assert self._session is not None
                pf.next_query = now + self.cfg.belief_retry_s
                pf.query = self._queries.ask(self._session, target_id, t)
            if belief is None and pf.query is not None:
                answer = self._queries.result(pf.query)
                if answer is None:
                    return  # the estimator's answer is on its way; later frames wait behind this one
                pf.query = None
                belief, err = answer
                # The estimator has moved past this time (e.g. frames sent again to a restarted planner):
                # waiting cannot bring a belief for it.
                too_old = "time_order" in err
            if belief is None:
                belief = self._beliefs.predicted_to(target_id, t)
                predicted = belief is not None
            if belief is None:
                if now - pf.t_rx < self.cfg.frame_wait_s and not too_old:
                    return
                robot.pending.pop(0)
                robot.frames_handled += 1
                self.counters.incr("depth.dropped_no_belief")
                log.warning(
                    "planner: robot %s frame t=%r dropped: no belief of target %s at that time",
                    robot_id,
                    t,
                    target_id,
                )
                continue
            robot.pending.pop(0)
            robot.frames_handled += 1
            try:
                robot.session.integrate_frame(pf.frame, belief)
            except Exception as exc:  # a frame the map rejects must not stop the service
                self.counters.incr("depth.fuse_failed")
                log.warning("planner: robot %s frame t=%r not fused: %s", robot_id, t, exc)
                continue
            robot.frames_fused += 1
            self.counters.incr("depth.fused_predicted" if predicted else "depth.fused")

    # -- helpers ---------------------------------------------------------------------------------------
    def _robot(self, robot_id: str) -> RobotState:
        robot = self._robots.get(robot_id)
        if robot is None:
            from planner import PlanningSession

            robot = RobotState(session=PlanningSession(self.map_config, self.planner_config))
            self._robots[robot_id] = robot
            self.counters.incr("robots_created")
            log.info("planner: new robot %s (fresh map)", robot_id)
            while len(self._robots) > self.cfg.max_robots:
                old, _ = self._robots.popitem(last=False)
                log.info("planner: forgot robot %s (least recently used)", old)
        else:
            self._robots.move_to_end(robot_id)
        return robot
