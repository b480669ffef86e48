"""``mua-nbv sim``: the simulator as a Zenoh participant — the episode loop through the Zenoh ports.

It runs exactly ``sim.episode.run_episode`` (the loop the in-process experiments run) with
``ZenohEstimatorPort`` / ``ZenohPlannerPort`` instead of the local ports, so the same seed and config
give the same viewpoints and completeness as in one process. It waits for the estimator's and the
planner's liveliness tokens first (bounded), so the services may be started in any order.

``step_period_s`` paces the loop (a minimum wall time between plan queries, like a robot executing
its viewpoints in real time); the default 0 runs as fast as the services answer.
"""

from __future__ import annotations

import json
import logging
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
from bridge.errors import BridgeError
from bridge.net.presence import Presence
from bridge.net.session import ZenohSettings, open_session

if TYPE_CHECKING:
    from mapping import DepthFrame
    from planner import PlanRequest, PlanResult
    from sim.settings import SystemConfig

log = logging.getLogger(__name__)


class ServicesUnavailableError(BridgeError):
    """The estimator or the planner never showed up."""


@dataclass(frozen=True)
class SimNodeOptions:
    seed: int = 0
    episode_id: str | None = None  # None: a fresh id per run (fresh estimator and planner state)
    estimator_timeout_s: float = 5.0
    plan_timeout_s: float = 10.0
    plan_retries: int = 3
    wait_services_s: float = 30.0
    step_period_s: float = 0.0
    record_path: str | None = None  # an MCAP file: the session recorded from this participant


class _PacedPlanner:
    """A ``PlannerPort`` that keeps plan queries at least ``period_s`` apart (wall time)."""

    def __init__(self, inner: ZenohPlannerPort, period_s: float) -> None:
        self.inner = inner
        self.period_s = period_s
        self._last = -float("inf")

    def start_episode(self, episode_id: str) -> None:
        self.inner.start_episode(episode_id)

    def integrate(self, frame: DepthFrame) -> Any:
        return self.inner.integrate(frame)

    def plan(self, request: PlanRequest) -> PlanResult:
        wait = self._last + self.period_s - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        self._last = time.monotonic()
        return self.inner.plan(request)


def wait_for_services(session: Any, settings: ZenohSettings, timeout_s: float) -> None:
    """Block until an estimator and a planner are alive, or raise ``ServicesUnavailableError``."""
    deadline = time.monotonic() + timeout_s
    for node in ("estimator", "planner"):
        presence = Presence(session, settings.keys, node)
        try:
            if not presence.wait_alive(max(0.0, deadline - time.monotonic())):
                raise ServicesUnavailableError(
                    f"no {node} alive under prefix {settings.prefix!r} after {timeout_s:.0f} s "
                    f"(is `mua-nbv {node}` running and reachable? connect={list(settings.connect)})"
                )
        finally:
            presence.close()


def run_sim(
    settings: ZenohSettings,
    config: SystemConfig,
    options: SimNodeOptions,
    out_dir: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    viewer: Any = None,
) -> tuple[Any, dict[str, Any]]:
    """One episode through Zenoh; writes the report to ``out_dir`` when given; ``viewer`` (a
    ``bridge.viewer`` object, default off) draws it.

    Returns ``(EpisodeResult, network_log)``; ``network_log`` has every plan query's attempts, degraded
    flag and latency, and how many beliefs the estimator port answered locally while it was lost.
    """
    from bridge.viewer import NullViewer
    from bridge.viewer.episode_view import ViewedEstimator, ViewedPlanner, log_episode
    from sim.episode import run_episode

    view = viewer if viewer is not None else NullViewer()
    # a valid ROS 2 name token too ([A-Za-z_][A-Za-z0-9_]*), so the keys map to ROS topics
    episode_id = options.episode_id or f"ep{options.seed}_{uuid.uuid4().hex[:8]}"
    with open_session(settings) as session:
        wait_for_services(session, settings, options.wait_services_s)
        est = ZenohEstimatorPort(session, settings.keys, episode_id, timeout_s=options.estimator_timeout_s)
        plan = ZenohPlannerPort(
            session, settings.keys, episode_id, timeout_s=options.plan_timeout_s, retries=options.plan_retries
        )
        planner_port: Any = _PacedPlanner(plan, options.step_period_s) if options.step_period_s > 0 else plan
        recorder = _Recorder(session, settings, options.record_path) if options.record_path else None
        est_view = ViewedEstimator(est, view)
        size = (config.camera.width, config.camera.height)
        plan_view = ViewedPlanner(planner_port, view, est_view, config.map, config.planner, size)
        try:
            result = run_episode(
                config, est_view, plan_view, seed=options.seed, episode_id=episode_id, progress=progress
            )
            log_episode(view, result, _surface_points(config))
        finally:
            if recorder is not None:
                recorder.stop()
            est.close()
            plan.close()
        network_log = {
            "episode_id": episode_id,
            "endpoints": {"connect": list(settings.connect), "listen": list(settings.listen)},
            "estimator_fallbacks": est.fallbacks,
            "plans": [asdict(a) for a in plan.log],
        }
    if out_dir is not None:
        write_outputs(Path(out_dir), result, config, network_log)
    return result, network_log


class _Recorder:
    """``bridge.tools.record`` on the simulator's own session (it is linked to both services)."""

    def __init__(self, session: Any, settings: ZenohSettings, path: str) -> None:
        import threading

        from bridge.tools.record import record

        self._stop = threading.Event()
        ready = threading.Event()
        self._thread = threading.Thread(
            target=record, args=(session, settings.keys, path, self._stop, ready), daemon=True
        )
        self._thread.start()
        ready.wait(5.0)
        time.sleep(0.2)  # the services learn of the subscriber before the first measurement

    def stop(self) -> None:
        time.sleep(0.3)  # the planner's outputs of the last plan are on their way
        self._stop.set()
        self._thread.join(10.0)


def _surface_points(config: SystemConfig) -> Any:
    """The target's mesh vertices (object frame) for the view; None if the mesh cannot be loaded."""
    from sim.meshes import load_target

    try:
        return load_target(config.sim.target, config.sim.object_size_m, config.sim.up_axis).vertices
    except Exception as exc:  # the view is optional; the episode already ran with this mesh
        log.warning("viewer: no target mesh for the view: %s", exc)
        return None


def write_outputs(out_dir: Path, result: Any, config: SystemConfig, network_log: dict[str, Any]) -> None:
    """The simulator's report folder (``sim.report``) plus ``network.json`` with the query log."""
    from sim.report import write_report

    out_dir.mkdir(parents=True, exist_ok=True)
    write_report(out_dir, [result], config)
    (out_dir / "network.json").write_text(json.dumps(network_log, indent=2) + "\n")
