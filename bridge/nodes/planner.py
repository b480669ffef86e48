"""``mua-nbv planner``: the planner service.

Inputs (docs/wire.md): depth frames on ``robot/*/depth``, beliefs on ``target/*/belief``, plan queries
on ``robot/*/plan``, and the estimator's liveliness token. One ``PlanningSession`` per robot id (a new
id is a fresh map; the simulator uses a fresh id per episode).

Zenoh callbacks only hand over what they receive; a single loop owned by ``run`` does all the work.
Depth frames go to a bounded queue per robot (``bridge.nodes.planner_inbox``: a payload over
``max_depth_bytes`` is refused from its length, and past the per-robot bound the oldest waiting frame
is dropped, ``depth.dropped_stale``); every other input goes to one event queue, bounded for the inputs
peers send (beliefs, plan queries: ``events.dropped_overflow``, a plan is answered with an error).
Each pass of the loop reads the events, answers every plan that is due, then fuses at most one frame,
taking robots in turn: a flood from one robot delays another robot's plan by one fusion at most.
Each robot's frames are fused in the order they were sent. The plan query's attachment ``frames=<n>``
says how many frames the client sent for this robot; the plan waits (bounded) until frames 1..n are
handled, which makes the result independent of network timing; those frames are the last the bound
drops (see ``planner_inbox``).

Each frame is fused in the object frame estimated at the frame's time: the belief with exactly that
``t`` from the belief stream, else a ``belief/at?t=`` query; while neither is available the frame
waits (bounded). A plan asks ``belief/at`` for the planning and the execution time. Those queries
never block the loop (``bridge.nodes.belief_queries``): their answers come back through the same
queue, and the frame or plan waiting for one goes ahead when it arrives, or degraded at its timeout.
Each handled frame's fusion outcome goes back on ``robot/{id}/fusion`` once final (``planner_poses``).
When the estimator is lost (liveliness) plans are answered from the last belief propagated to the
planning / execution time, flagged ``degraded`` with the reason; when it is back the node returns to
normal by itself.
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError
from bridge.net.session import ZenohSettings, listening, open_session
from bridge.nodes.belief_queries import BeliefQueries, Replies
from bridge.nodes.counters import Counters
from bridge.nodes.estimator_watch import EstimatorWatch
from bridge.nodes.planner_checkpoints import MapCheckpoints
from bridge.nodes.planner_frames import FrameHandling
from bridge.nodes.planner_inbox import FrameInbox
from bridge.nodes.planner_state import (
    BeliefCache,
    PendingPlan,
    PlannerNodeConfig,
    RobotState,
)

if TYPE_CHECKING:
    import zenoh

    from mapping import MapConfig
    from mapping.registration import RegistrationConfig
    from planner import PlannerConfig

log = logging.getLogger(__name__)


@dataclass
class _Event:
    kind: str  # "wake" | "belief" | "plan" | "alive" | "belief_at"
    item: Any
    t_rx: float = field(default_factory=time.monotonic)


class PlannerNode(FrameHandling):
    """The planner service. ``run(stop_event)`` blocks until the event is set."""

    def __init__(
        self,
        settings: ZenohSettings,
        map_config: MapConfig | None = None,
        planner_config: PlannerConfig | None = None,
        node_config: PlannerNodeConfig | None = None,
        node_id: str = "p0",
        registration: RegistrationConfig | None = None,
    ) -> None:
        from mapping import MapConfig
        from planner import PlannerConfig

        cfg = node_config or PlannerNodeConfig()
        if settings.max_message_bytes == 0:
            # zenoh keeps the memory of a reassembled message (a 400 MB payload stayed resident after it
            # was refused): over twice the depth limit the transport drops it unassembled, uncounted;
            # between the limit and that, the length check refuses it (depth.rejected.too_large).
            settings = dataclasses.replace(settings, max_message_bytes=2 * cfg.max_depth_bytes + 1024 * 1024)
        self.settings = settings
        self.keys = settings.keys
        self.map_config = map_config or MapConfig()
        self.planner_config = planner_config or PlannerConfig()
        self.registration = registration  # mode "on": frames are registered and poses published
        self._awaited = {}
        self.cfg = cfg
        self.node_id = node_id
        self.keys.alive("planner", node_id)  # a node id that is not one key chunk fails here, not in run()
        self.counters = Counters("planner", node_id)
        self._events: queue.Queue[_Event] = queue.Queue()
        self._inbox = FrameInbox(
            self.counters,
            max_bytes=self.cfg.max_depth_bytes,
            per_robot=self.cfg.max_pending_frames,
            per_robot_bytes=self.cfg.max_pending_bytes,
            total_bytes=self.cfg.max_queued_bytes,
            max_robots=self.cfg.max_robots,
            idle_s=self.cfg.robot_idle_s,
        )
        self._checkpoints = MapCheckpoints(  # durable maps: off unless cfg.state_dir is set
            None if cfg.state_dir is None else Path(cfg.state_dir),
            self.counters,
            self._inbox,
            cfg.checkpoint_frames,
            cfg.checkpoint_s,
        )
        self._turn = 0  # round-robin position over robots with frames
        self._robots: OrderedDict[str, RobotState] = OrderedDict()
        self._beliefs = BeliefCache()
        self._watch = EstimatorWatch(self.cfg.estimator_silence_s)
        self._pending_plans: list[PendingPlan] = []
        self._session: zenoh.Session | None = None
        self._status_due = False
        self._queries = BeliefQueries(
            self.keys, self.cfg.belief_query_timeout_s, self.counters, self._on_query_done
        )

    def _on_query_done(self, qid: int, replies: Replies) -> None:  # zenoh thread: hand over only
        self._events.put(_Event("belief_at", (qid, replies)))

    # -- zenoh threads: hand over, bounded -----------------------------------------------------------
    def _on_depth_sample(self, sample: Any) -> None:
        try:
            robot_id = self.keys.parse_robot(str(sample.key_expr))
        except CodecError as exc:
            self._reject("depth", exc)
            return
        if self._inbox.offer(robot_id, sample.payload):
            self._wake()

    def _wake(self) -> None:
        if self._events.empty():  # the loop may be waiting on the queue: frames are work too
            self._events.put(_Event("wake", None))

    def _offer_event(self, ev: _Event) -> None:
        """A peer's belief or plan query, unless it is over the JSON size limit or the event queue is
        full (then refused and counted): what waits is at most ``max_events`` x ``MAX_JSON_BYTES``."""
        from bridge.wire.fields import MAX_JSON_BYTES

        payload = ev.item.payload
        size = 0 if payload is None else len(payload)
        if size > MAX_JSON_BYTES:
            exc = CodecError("too_large", f"payload of {size} bytes exceeds the limit of {MAX_JSON_BYTES}")
            self._reject(ev.kind, exc)
            if ev.kind == "plan":
                self.counters.incr("plan.queries")
                self._reply_error(ev.item, f"bad plan request: {exc}")
            return
        if self._events.qsize() < self.cfg.max_events:
            self._events.put(ev)
            return
        self.counters.incr("events.dropped_overflow")
        if ev.kind == "plan":
            self._reply_error(ev.item, "planner overloaded: too many inputs waiting")

    # -- lifecycle -----------------------------------------------------------------------------------
    def run(self, stop_event: threading.Event) -> None:
        k = self.keys
        with open_session(self.settings) as session:
            self._session = session
            put = self._events.put
            subs = [
                session.declare_subscriber(k.depth("*"), self._on_depth_sample),
                session.declare_subscriber(k.belief("*"), lambda s: self._offer_event(_Event("belief", s))),
                session.liveliness().declare_subscriber(
                    k.alive("estimator", "*"), lambda s: put(_Event("alive", s)), history=True
                ),
                # The estimator's status (every second) proves it is running, beyond its token.
                session.declare_subscriber(
                    k.status("estimator", "*"), lambda s: put(_Event("estimator_status", s))
                ),
            ]
            queryable = session.declare_queryable(k.plan("*"), lambda q: self._offer_event(_Event("plan", q)))
            self._await_estimator(stop_event)
            token = session.liveliness().declare_token(k.alive("planner", self.node_id))
            status_pub = session.declare_publisher(k.status("planner", self.node_id))
            log.info("planner %s up (prefix %s)", self.node_id, self.settings.prefix)
            next_status = 0.0
            try:
                while not stop_event.is_set():
                    self._read_events(timeout_s=self._loop_timeout())
                    self._check_estimator()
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
                self._checkpoints.save_all(dict(self._robots))  # durable maps: the last state
                token.undeclare()
                queryable.undeclare()
                for s in subs:
                    s.undeclare()
                self._session = None
        log.info("planner %s stopped: %s", self.node_id, self.counters.as_dict())

    def _read_events(self, timeout_s: float) -> None:
        """Handle the waiting events (at most ``cfg.max_events`` per pass), waiting ``timeout_s`` for one."""
        try:
            ev = self._events.get(timeout=timeout_s) if timeout_s > 0 else self._events.get_nowait()
        except queue.Empty:
            return
        for _ in range(self.cfg.max_events):
            self._dispatch(ev)
            try:
                ev = self._events.get_nowait()
            except queue.Empty:
                return
        self._dispatch(ev)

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
            self._check_estimator()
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
                "pending": len(r.pending) + self._inbox.waiting(rid),
            }
            for rid, r in self._robots.items()
        }
        session = self._session
        listen = listening(session) if session is not None else []
        zid = str(session.zid()) if session is not None else ""  # what plan clients bind to
        return self.counters.to_json(
            estimator_alive=self.estimator_alive, robots=robots, listen=listen, zid=zid
        )

    # -- dispatch (all in the loop thread) -------------------------------------------------------------
    def _dispatch(self, ev: _Event) -> None:
        try:
            if ev.kind == "wake":
                pass
            elif ev.kind == "belief":
                self._on_belief(ev)
            elif ev.kind == "plan":
                self._on_plan(ev)
            elif ev.kind == "alive":
                self._on_alive(ev)
            elif ev.kind == "estimator_status":
                self._watch.evidence(ev.t_rx)
                self._check_estimator()
            elif ev.kind == "belief_at":
                self._queries.on_done(*ev.item)
        except Exception as exc:  # one bad input must never stop the service
            self.counters.incr(f"{ev.kind}.internal_error")
            log.exception("planner: unexpected error handling a %s input: %s", ev.kind, exc)
            if ev.kind == "plan":
                self._reply_error(ev.item, f"internal error: {type(exc).__name__}: {exc}")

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
        self._pose_confirmed(target_id, msg.measurement)
        self._watch.evidence(ev.t_rx)

    def _on_alive(self, ev: _Event) -> None:
        import zenoh

        self._watch.token(str(ev.item.key_expr), present=ev.item.kind != zenoh.SampleKind.DELETE)
        self._check_estimator()

    def _check_estimator(self) -> None:
        """Count and log a change of the estimator's state (token plus recent traffic)."""
        now = time.monotonic()
        change = self._watch.update(now)
        if change is None:
            return
        self._status_due = True  # peers see the change now, not at the next period
        if change == "lost":
            self.counters.incr("estimator_lost")
            log.warning(
                "planner: estimator lost (%s); plans are degraded until it is back", self._watch.why_not(now)
            )
        else:
            self.counters.incr("estimator_up")
            level = logging.WARNING if self.counters["estimator_lost"] else logging.INFO
            log.log(level, "planner: estimator available (%s)", ", ".join(sorted(self._watch.tokens)))

    # -- pending work ----------------------------------------------------------------------------------
    def _service_pending(self) -> None:
        """Plans first (every one that is due), then at most one fusion, robots taken in turn."""
        for robot_id in self._inbox.pop_evicted():
            self._robots.pop(robot_id, None)
        for robot_id, robot in self._robots.items():
            robot.frames_handled += self._inbox.pop_dropped(robot_id)
            if robot.pending:
                self._inbox.touch(robot_id)  # a frame waiting for its belief: the robot is not idle
        self._expire_poses(time.monotonic())
        self._answer_due_plans(time.monotonic())
        self._fuse_one(time.monotonic())

    def _answer_due_plans(self, now: float) -> None:
        still: list[PendingPlan] = []
        waiting: set[str] = set()  # robots with an earlier plan still waiting: plans answer in order
        for p in self._pending_plans:
            robot = self._robots.get(p.robot_id)  # a plan never creates a map
            self._inbox.touch(p.robot_id)
            if p.robot_id in waiting or not self._frames_ready(p, robot, now):
                waiting.add(p.robot_id)
                still.append(p)
                continue
            beliefs = self._plan_beliefs(p)
            if beliefs is None:  # the estimator's answers are on their way
                waiting.add(p.robot_id)
                still.append(p)
                continue
            if robot is None:
                robot = self._scratch_robot(p.robot_id)
            self._answer_plan(p, robot, *beliefs)
        self._pending_plans = still
