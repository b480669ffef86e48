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

The node wires stages passed in or built by its constructor, sharing state through explicit objects
(``planner_state``: the ``Link`` to the session, the robot table, the belief cache): ingest
(``planner_ingest``: zenoh callbacks hand over, bounded) -> frame inbox (``planner_inbox``) -> fusion
(``planner_frames``) with poses and fusion outcomes (``planner_poses``); plans (``planner_plans``) ->
outputs (``plan_outputs``); durable maps (``planner_checkpoints``).
"""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError
from bridge.net.session import ZenohSettings, listening, open_session
from bridge.nodes.belief_queries import BeliefQueries
from bridge.nodes.counters import Counters
from bridge.nodes.estimator_watch import EstimatorWatch
from bridge.nodes.planner_checkpoints import MapCheckpoints
from bridge.nodes.planner_frames import FrameStage
from bridge.nodes.planner_inbox import FrameInbox
from bridge.nodes.planner_ingest import Event, Ingest
from bridge.nodes.planner_plans import PlanStage
from bridge.nodes.planner_poses import PoseStage
from bridge.nodes.planner_state import BeliefCache, Link, PlannerNodeConfig, RobotState, reject

if TYPE_CHECKING:
    from mapping import MapConfig
    from mapping.registration import RegistrationConfig
    from planner import PlannerConfig

__all__ = ["Event", "PlannerNode", "PlannerNodeConfig"]

log = logging.getLogger(__name__)


class PlannerNode:
    """The planner service. ``run(stop_event)`` blocks until the event is set.

    ``ready`` is set once the subscribers, the queryable and the token are declared; ``counters`` can
    be read from any thread. ``outputs`` (``plan_outputs.PlanOutputs``) runs after every answered plan.
    """

    def __init__(
        self,
        settings: ZenohSettings,
        map_config: MapConfig | None = None,
        planner_config: PlannerConfig | None = None,
        node_config: PlannerNodeConfig | None = None,
        node_id: str = "p0",
        registration: RegistrationConfig | None = None,
        outputs: Any = None,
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
        self.cfg = cfg
        self.node_id = node_id
        self.keys.alive("planner", node_id)  # a node id that is not one key chunk fails here, not in run()
        self.counters = Counters("planner", node_id)
        self.ready = threading.Event()
        self.link = Link()
        self.robots: OrderedDict[str, RobotState] = OrderedDict()
        self.beliefs = BeliefCache()
        self.watch = EstimatorWatch(cfg.estimator_silence_s)
        self.inbox = FrameInbox(
            self.counters,
            max_bytes=cfg.max_depth_bytes,
            per_robot=cfg.max_pending_frames,
            per_robot_bytes=cfg.max_pending_bytes,
            total_bytes=cfg.max_queued_bytes,
            max_robots=cfg.max_robots,
            idle_s=cfg.robot_idle_s,
        )
        self.ingest = Ingest(self.keys, self.counters, self.inbox, cfg.max_events)
        self._wire(outputs)
        self._status_due = False

    def _wire(self, outputs: Any) -> None:
        """The stages, over the shared objects built by the constructor."""
        cfg = self.cfg
        self.checkpoints = MapCheckpoints(  # durable maps: off unless cfg.state_dir is set
            None if cfg.state_dir is None else Path(cfg.state_dir),
            self.counters,
            self.inbox,
            cfg.checkpoint_frames,
            cfg.checkpoint_s,
        )
        self.queries = BeliefQueries(
            self.keys, cfg.belief_query_timeout_s, self.counters, self.ingest.on_query_done
        )
        self.poses = PoseStage(self.keys, self.counters, self.node_id, cfg.pose_wait_s, self.link)
        shared = (self.link, self.robots, self.inbox, self.beliefs)
        estimator = (self.watch, self.queries, self.poses)
        configs = (self.map_config, self.planner_config, self.registration)
        self.frames = FrameStage(cfg, self.counters, shared, estimator, self.checkpoints, configs)
        self.plans = PlanStage(
            self.keys, cfg, self.counters, shared, estimator, self.frames.scratch_robot, outputs
        )

    @property
    def outputs(self) -> Any:
        return self.plans.outputs

    @outputs.setter
    def outputs(self, value: Any) -> None:
        self.plans.outputs = value

    @property
    def estimator_alive(self) -> bool:
        """A token and recent traffic from the estimator (``EstimatorWatch``)."""
        return self.watch.alive

    # -- lifecycle -----------------------------------------------------------------------------------
    def run(self, stop_event: threading.Event) -> None:
        k, ingest = self.keys, self.ingest
        with open_session(self.settings) as session:
            self.link.session = session
            subs = [
                session.declare_subscriber(k.depth("*"), ingest.on_depth_sample),
                session.declare_subscriber(k.belief("*"), lambda s: ingest.offer(Event("belief", s))),
                session.liveliness().declare_subscriber(
                    k.alive("estimator", "*"), lambda s: ingest.put("alive", s), history=True
                ),
                # The estimator's status (every second) proves it is running, beyond its token.
                session.declare_subscriber(
                    k.status("estimator", "*"), lambda s: ingest.put("estimator_status", s)
                ),
            ]
            queryable = session.declare_queryable(k.plan("*"), lambda q: ingest.offer(Event("plan", q)))
            self._await_estimator(stop_event)
            token = session.liveliness().declare_token(k.alive("planner", self.node_id))
            status_pub = session.declare_publisher(k.status("planner", self.node_id))
            log.info("planner %s up (prefix %s)", self.node_id, self.settings.prefix)
            self.ready.set()
            try:
                self._loop(stop_event, status_pub)
            finally:
                # Unanswered queries are finished with an error, so no client waits for its timeout.
                self.plans.close()
                ingest.drain()
                self.checkpoints.save_all(dict(self.robots))  # durable maps: the last state
                token.undeclare()
                queryable.undeclare()
                for s in subs:
                    s.undeclare()
                self.link.session = None
        log.info("planner %s stopped: %s", self.node_id, self.counters.as_dict())

    def _loop(self, stop_event: threading.Event, status_pub: Any) -> None:
        next_status = 0.0
        while not stop_event.is_set():
            self._read_events(timeout_s=self._loop_timeout())
            self._check_estimator()
            self._service_pending()
            now = time.monotonic()
            if now >= next_status or self._status_due:
                self._status_due = False
                status_pub.put(self.status_json(), encoding="application/json")
                next_status = now + self.cfg.status_period_s

    def _loop_timeout(self) -> float:
        """How long the loop may wait for an event: a short wait while a plan's answers are near, none
        after a pass that fused a frame (more may be ready), else 50 ms (a frame blocked on its belief
        is woken by the answer's event, a new frame by its own)."""
        if self.plans.answer_near(time.monotonic()):
            return 0.002
        return 0.0 if self.frames.fused_last_pass else 0.05

    def _read_events(self, timeout_s: float) -> None:
        """Handle the waiting events (at most ``cfg.max_events`` per pass), waiting ``timeout_s`` for one."""
        events = self.ingest.events
        try:
            ev = events.get(timeout=timeout_s) if timeout_s > 0 else events.get_nowait()
        except queue.Empty:
            return
        for _ in range(self.cfg.max_events):
            self._dispatch(ev)
            try:
                ev = events.get_nowait()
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
                self._dispatch(self.ingest.events.get(timeout=0.05))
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
                "pending": len(r.pending) + self.inbox.waiting(rid),
            }
            for rid, r in self.robots.items()
        }
        session = self.link.session
        listen = listening(session) if session is not None else []
        zid = str(session.zid()) if session is not None else ""  # what plan clients bind to
        return self.counters.to_json(
            estimator_alive=self.estimator_alive, robots=robots, listen=listen, zid=zid
        )

    # -- dispatch (all in the loop thread) -------------------------------------------------------------
    def _dispatch(self, ev: Event) -> None:
        try:
            if ev.kind == "wake":
                pass
            elif ev.kind == "belief":
                self._on_belief(ev)
            elif ev.kind == "plan":
                self.plans.on_plan(ev)
            elif ev.kind == "alive":
                self._on_alive(ev)
            elif ev.kind == "estimator_status":
                self.watch.evidence(ev.t_rx)
                self._check_estimator()
            elif ev.kind == "belief_at":
                self.queries.on_done(*ev.item)
        except Exception as exc:  # one bad input must never stop the service
            self.counters.incr(f"{ev.kind}.internal_error")
            log.exception("planner: unexpected error handling a %s input: %s", ev.kind, exc)
            if ev.kind == "plan":
                self.plans.reply_error(ev.item, f"internal error: {type(exc).__name__}: {exc}")

    def _on_belief(self, ev: Event) -> None:
        from bridge.wire.codecs import decode_belief

        sample = ev.item
        try:
            target_id = self.keys.parse_target(str(sample.key_expr))
            msg = decode_belief(sample.payload.to_bytes())
        except CodecError as exc:
            reject(self.counters, "belief", exc)
            return
        if msg.target_id != target_id:
            why = f"payload target {msg.target_id!r} != key {target_id!r}"
            reject(self.counters, "belief", CodecError("bad_target", why))
            return
        self.counters.incr("belief.received")
        self.beliefs.add(target_id, msg.current)
        self.poses.confirmed(target_id, msg.measurement)
        self.watch.evidence(ev.t_rx)

    def _on_alive(self, ev: Event) -> None:
        import zenoh

        self.watch.token(str(ev.item.key_expr), present=ev.item.kind != zenoh.SampleKind.DELETE)
        self._check_estimator()

    def _check_estimator(self) -> None:
        """Count and log a change of the estimator's state (token plus recent traffic)."""
        now = time.monotonic()
        change = self.watch.update(now)
        if change is None:
            return
        self._status_due = True  # peers see the change now, not at the next period
        if change == "lost":
            self.counters.incr("estimator_lost")
            log.warning(
                "planner: estimator lost (%s); plans are degraded until it is back", self.watch.why_not(now)
            )
        else:
            self.counters.incr("estimator_up")
            level = logging.WARNING if self.counters["estimator_lost"] else logging.INFO
            log.log(level, "planner: estimator available (%s)", ", ".join(sorted(self.watch.tokens)))

    # -- pending work ----------------------------------------------------------------------------------
    def _service_pending(self) -> None:
        """Plans first (every one that is due), then at most one fusion, robots taken in turn."""
        for robot_id in self.inbox.pop_evicted():
            self.robots.pop(robot_id, None)
            self.frames.forget_unused_maps()
        for robot_id, robot in self.robots.items():
            robot.frames_handled += self.inbox.pop_dropped(robot_id)
            if robot.pending:
                self.inbox.touch(robot_id)  # a frame waiting for its belief: the robot is not idle
        self.poses.expire(time.monotonic())
        self.plans.answer_due(time.monotonic())
        now = time.monotonic()
        self.frames.fuse_one(now, hold=self.plans.answer_near(now))
