"""``mua-nbv planner``: the planner service.

Inputs (design.md §6): depth frames on ``robot/*/depth``, beliefs on ``target/*/belief``, plan queries
on ``robot/*/plan``, and the estimator's liveliness token. One ``PlanningSession`` per robot id (a new
id is a fresh map; the simulator uses a fresh id per episode).

Zenoh callbacks only put what they receive on one queue; a single loop owned by ``run`` does all the
work, in arrival order, so frames are fused in the order they were sent and a plan sees every frame
published before it. The plan query's attachment ``frames=<n>`` says how many frames the client sent
for this robot; the plan waits (bounded) until that many were handled, which makes the result
independent of network timing.

Each frame is fused in the object frame estimated at the frame's time: the belief with exactly that
``t`` from the belief stream, else a ``belief/at?t=`` query; while neither is available the frame
waits (bounded). When the estimator is lost (liveliness) plans are answered from the last belief
propagated to the planning / execution time, flagged ``degraded`` with the reason; when it is back
the node returns to normal by itself.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from bridge.errors import BridgeError, CodecError
from bridge.nodes.counters import Counters
from bridge.nodes.planner_state import (
    BeliefCache,
    PendingFrame,
    PendingPlan,
    PlannerNodeConfig,
    RobotState,
    mark_degraded,
    parse_frames_attachment,
)
from bridge.nodes.presence import error_text
from bridge.nodes.session import ZenohSettings, open_session

if TYPE_CHECKING:
    import zenoh

    from estimator.belief import Belief
    from mapping import MapConfig
    from planner import PlannerConfig

log = logging.getLogger(__name__)


@dataclass
class _Event:
    kind: str  # "depth" | "belief" | "plan" | "alive"
    item: Any
    t_rx: float = field(default_factory=time.monotonic)


class PlannerNode:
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
        return self.counters.to_json(estimator_alive=self.estimator_alive, robots=robots)

    @property
    def estimator_alive(self) -> bool:
        return bool(self._estimators)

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
        except Exception as exc:  # one bad input must never stop the service
            self.counters.incr(f"{ev.kind}.internal_error")
            log.exception("planner: unexpected error handling a %s input: %s", ev.kind, exc)
            if ev.kind == "plan":
                self._reply_error(ev.item, f"internal error: {type(exc).__name__}: {exc}")

    def _reject(self, kind: str, exc: CodecError | BridgeError) -> None:
        reason = getattr(exc, "reason", "bad_input")
        self.counters.reject(reason, prefix=f"{kind}.")
        # One line per rejection, but only the first few at warning level (a flood must not flood logs).
        level = logging.WARNING if self.counters[f"{kind}.rejected"] <= 5 else logging.DEBUG
        log.log(level, "planner: rejected %s payload: %s", kind, exc)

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

    def _on_plan(self, ev: _Event) -> None:
        from bridge.wire.codecs import decode_plan_request

        query = ev.item
        self.counters.incr("plan.queries")
        try:
            robot_id = self.keys.parse_robot(str(query.key_expr))
            payload = query.payload
            if payload is None:
                raise CodecError("empty", "plan query without a payload")
            request, episode_id = decode_plan_request(payload.to_bytes())
            frames_expected = parse_frames_attachment(query.attachment)
        except CodecError as exc:
            self._reject("plan", exc)
            self._reply_error(query, f"bad plan request: {exc}")
            return
        self._pending_plans.append(
            PendingPlan(
                query=query,
                robot_id=robot_id,
                request=request,
                episode_id=episode_id,
                frames_expected=frames_expected,
                t_rx=ev.t_rx,
            )
        )

    # -- pending work ----------------------------------------------------------------------------------
    def _service_pending(self) -> None:
        now = time.monotonic()
        for robot_id, robot in list(self._robots.items()):
            self._advance_frames(robot_id, robot, now)
        still: list[PendingPlan] = []
        for p in self._pending_plans:
            robot = self._robot(p.robot_id)
            waited = now - p.t_rx
            if p.frames_expected is not None and robot.frames_handled < p.frames_expected:
                if waited < self.cfg.plan_frames_wait_s:
                    still.append(p)
                    continue
                self.counters.incr("plan.frames_missing")
                log.warning(
                    "planner: robot %s plan went ahead with %d of %d announced frames",
                    p.robot_id,
                    robot.frames_handled,
                    p.frames_expected,
                )
            self._answer_plan(p, robot)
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
            predicted = False
            too_old = False
            if belief is None and self.estimator_alive and now >= pf.next_query:
                pf.next_query = now + self.cfg.belief_retry_s
                belief, err = self._query_belief(target_id, t)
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
                robot.session.integrate(pf.frame.depth_m, pf.frame.K, pf.frame.T_world_cam, belief)
            except Exception as exc:  # a frame the map rejects must not stop the service
                self.counters.incr("depth.fuse_failed")
                log.warning("planner: robot %s frame t=%r not fused: %s", robot_id, t, exc)
                continue
            robot.frames_fused += 1
            self.counters.incr("depth.fused_predicted" if predicted else "depth.fused")

    def _answer_plan(self, p: PendingPlan, robot: RobotState) -> None:
        from bridge.wire.codecs import encode_plan_reply

        req = p.request
        target_id = self._target_of(p.robot_id)
        t_exec = req.t_s + req.dt_s
        reason = ""
        current = predicted = None
        if self.estimator_alive:
            current, err1 = self._query_belief(target_id, req.t_s)
            predicted, err2 = self._query_belief(target_id, t_exec) if current is not None else (None, "")
            if current is None or predicted is None:
                reason = f"belief query failed ({err1 or err2})"
        else:
            reason = "estimator lost"
        if current is None or predicted is None:
            current = self._beliefs.predicted_to(target_id, req.t_s)
            predicted = self._beliefs.predicted_to(target_id, t_exec)
            if current is None or predicted is None:
                self.counters.incr("plan.no_belief")
                self._reply_error(
                    p.query, f"no belief of target {target_id!r} at or before t={req.t_s!r} ({reason})"
                )
                return
        try:
            result = robot.session.plan(
                current,
                predicted,
                req.robot_pose,
                req.limits,
                req.dt_s,
                rng_seed=req.rng_seed,
                policy=req.policy,
            )
        except Exception as exc:  # a request the planner rejects gets an error reply
            self.counters.incr("plan.failed")
            log.warning("planner: robot %s plan failed: %s: %s", p.robot_id, type(exc).__name__, exc)
            self._reply_error(p.query, f"plan failed: {type(exc).__name__}: {exc}")
            return
        if reason:
            result = mark_degraded(result, reason)
            self.counters.incr("plan.degraded")
        self.counters.incr("plan.answered")
        with p.query as q:
            q.reply(q.key_expr, encode_plan_reply(result))

    # -- helpers ---------------------------------------------------------------------------------------
    def _target_of(self, robot_id: str) -> str:
        return self.cfg.target_id or robot_id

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

    def _query_belief(self, target_id: str, t_s: float) -> tuple[Belief | None, str]:
        """Ask the estimator for the belief at ``t_s``; ``(belief, "")`` or ``(None, reason)``.

        Never cached: the belief at a time changes when a measurement at or before it arrives."""
        from bridge.wire.codecs import decode_belief_single

        assert self._session is not None
        selector = f"{self.keys.belief_at(target_id)}?t={t_s!r}"
        reason = "no reply"
        try:
            for reply in self._session.get(selector, timeout=self.cfg.belief_query_timeout_s):
                if reply.ok is not None:
                    belief = decode_belief_single(reply.ok.payload.to_bytes())
                    self.counters.incr("belief.queries_ok")
                    return belief, ""
                if reply.err is not None:
                    reason = "estimator error: " + error_text(reply.err.payload.to_bytes())
        except (CodecError, BridgeError) as exc:
            reason = f"bad belief reply: {exc}"
        self.counters.incr("belief.queries_failed")
        log.info("planner: belief of %s at t=%r unavailable: %s", target_id, t_s, reason)
        return None, reason

    def _reply_error(self, query: zenoh.Query, reason: str) -> None:
        from bridge.wire.codecs import encode_plan_error

        self.counters.incr("plan.errors_sent")
        try:
            with query as q:
                q.reply_err(encode_plan_error(reason))
        except Exception as exc:  # the querier may be gone; nothing else to do
            log.debug("planner: could not send an error reply: %s", exc)
