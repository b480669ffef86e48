"""Several robots, one moving object: the closed-loop episode of a team (``docs/multi-robot.md``).

The time line, the random streams and the metrics are ``sim.episode``'s (its helpers, not a copy):
one trajectory, one measurement stream and one estimator for the target, and R robots that start
spread evenly around it (robot i at the start azimuth + i * 360 / R degrees, or
``TeamConfig.start_spread_deg`` apart). At each step every robot still there plans
(``TeamPort.plan``: coordinated requests name the whole team, so the planner answers them from one
joint plan; independent robots plan alone on the shared map), moves to its chosen view, and its depth
frame (rendered in robot order) is fused into the target's one map. The completeness and shape curves
measure the union of every robot's returns. With one robot the episode is
``sim.episode.run_episode``'s, bit for bit (tested).

``TeamConfig.leave`` makes robots disappear: robot i is gone from iteration k on (no plan, no frame);
its teammates still name it, so their joint plans are degraded with the reason.

Records: the per-iteration keys of ``run_episode`` (the first robot's pose, camera geometry and plan;
``n_depth_points`` summed over the robots), plus ``robots``: every robot's pose and plan.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from mapping.geometry import wrap_angle
from planner.assignment import ReassignConfig
from planner.errors import ConfigError
from sim.episode import Episode, EpisodeResult, EpisodeRun, Observation, Scene, make_scene
from sim.episode_run import timed
from sim.errors import SimConfigError
from sim.ground_truth import backproject_depth
from sim.ports import DepthFrame, EstimatorPort, PlanRequest
from sim.settings import SystemConfig

#: How robots are paired with targets (``TeamConfig.assignment``).
ASSIGNMENTS = ("hungarian", "fixed")
_TARGET_KEYS = ("targets", "assignment", "target_spacing_m", "complete_frontier_voxels", "lost_cov_trace_m2")


@dataclass(frozen=True)
class TeamConfig:
    """``robots`` on the target; ``coordinated``: joint plans (else each robot plans alone on the
    shared map); ``leave``: ``(robot index, iteration)`` pairs, the robot gone from that iteration on;
    ``start_spread_deg``: azimuth between neighbouring robots at the start (None: 360 / robots).
    Several targets (``sim.team_targets``): ``targets`` moving objects ``target_spacing_m`` apart at
    the start; ``assignment`` "hungarian" (robots to targets by expected gain, re-assigned when a
    target's map completes -- at most ``complete_frontier_voxels`` frontier voxels -- or its belief
    degrades -- position covariance trace above ``lost_cov_trace_m2``) or "fixed" (robot i serves
    target i mod targets)."""

    robots: int = 2
    coordinated: bool = True
    leave: tuple[tuple[int, int], ...] = ()
    start_spread_deg: float | None = None
    targets: int = 1
    assignment: str = "hungarian"
    target_spacing_m: float = 6.0
    complete_frontier_voxels: int = 0
    lost_cov_trace_m2: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.robots, bool) or not isinstance(self.robots, int) or not 1 <= self.robots <= 16:
            raise SimConfigError(f"team.robots: expected an integer in 1..16, got {self.robots!r}")
        for pair in self.leave:
            if len(pair) != 2 or not 0 <= pair[0] < self.robots or pair[1] < 1:
                raise SimConfigError(
                    f"team.leave: expected (robot 0..{self.robots - 1}, iteration >= 1), got {pair}"
                )
        if isinstance(self.targets, bool) or not isinstance(self.targets, int) or not 1 <= self.targets <= 8:
            raise SimConfigError(f"team.targets: expected an integer in 1..8, got {self.targets!r}")
        if self.targets > self.robots:
            raise SimConfigError(f"team.targets: at most team.robots ({self.robots}), got {self.targets}")
        if self.assignment not in ASSIGNMENTS:
            raise SimConfigError(
                f"team.assignment: expected one of {', '.join(ASSIGNMENTS)}, got {self.assignment!r}"
            )
        if not (math.isfinite(self.target_spacing_m) and self.target_spacing_m > 0):
            raise SimConfigError(
                f"team.target_spacing_m: expected a number > 0, got {self.target_spacing_m!r}"
            )
        if self.targets > 1 and self.leave:
            raise SimConfigError("team.leave: not supported with several targets")
        try:
            ReassignConfig(self.complete_frontier_voxels, self.lost_cov_trace_m2)
        except ConfigError as exc:
            raise SimConfigError(f"team.{exc}") from None


def team_from_table(table: Any, where: str = "team") -> TeamConfig:
    """A ``TeamConfig`` from a config table (``leave`` as a list of pairs); an unknown key is a one-line
    error naming it."""
    if not isinstance(table, dict):
        raise SimConfigError(f"{where}: expected a table, got {table!r}")
    known = ("robots", "coordinated", "leave", "start_spread_deg", *_TARGET_KEYS)
    for key in table:
        if key not in known:
            raise SimConfigError(f"{where}.{key}: unknown key (known: {', '.join(known)})")
    leave = tuple(tuple(int(v) for v in pair) for pair in table.get("leave", ()))
    return TeamConfig(
        robots=table.get("robots", 2),
        coordinated=bool(table.get("coordinated", True)),
        leave=tuple((p[0], p[1]) if len(p) == 2 else (-1, 0) for p in leave),
        start_spread_deg=None if table.get("start_spread_deg") is None else float(table["start_spread_deg"]),
        **{key: _number(table[key], f"{where}.{key}") for key in _TARGET_KEYS if key in table},
    )


def _number(value: Any, where: str) -> Any:
    """A target table value as given (strings for ``assignment``); a bool or a non-number elsewhere is a
    one-line error."""
    if where.endswith(".assignment"):
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SimConfigError(f"{where}: expected a number, got {value!r}")
    return float(value) if where.endswith("_m") or where.endswith("_m2") else value


class TeamPort(Protocol):
    """The planner side of a team: one map for the target, a plan per robot per step."""

    def start_episode(self, episode_id: str, robot_ids: tuple[str, ...]) -> None: ...
    def integrate(self, robot_id: str, frame: DepthFrame) -> Any: ...
    def plan(self, requests: dict[str, PlanRequest]) -> dict[str, Any]: ...


def robot_ids(episode_id: str, n: int) -> tuple[str, ...]:
    """The robots' ids of an episode (one key chunk each)."""
    return tuple(f"{episode_id}-r{i}" for i in range(n))


def run_team_episode(
    cfg: SystemConfig,
    team_cfg: TeamConfig,
    estimator: EstimatorPort,
    team: TeamPort,
    *,
    seed: int,
    episode_id: str | None = None,
    scene: Scene | None = None,
) -> EpisodeResult:
    """One closed-loop episode of ``team_cfg.robots`` robots (module docstring); ``scene`` as for
    ``run_episode``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SimConfigError(f"seed must be an integer >= 0, got {seed!r}")
    if team_cfg.targets > 1:
        raise SimConfigError("several targets need a port per target: sim.team_targets.run_targets")
    own = scene is None
    sc = make_scene(cfg) if scene is None else scene
    try:
        return _TeamRun(cfg, team_cfg, estimator, team, sc, seed, episode_id or f"ep-{seed}").run()
    finally:
        if own:
            sc.close()


class _NoPlanner:
    """The single-robot planner port ``Episode`` holds; a team episode plans through its team port."""

    def start_episode(self, episode_id: str) -> None:
        raise SimConfigError("a team episode plans through its team port")

    integrate = plan = start_episode


class _TeamRun:
    """One team episode: ``sim.episode.Episode``'s steps (bootstrap, measure, render, execute, scoring,
    record) over one ``EpisodeRun``, with a pose per robot."""

    def __init__(
        self,
        cfg: SystemConfig,
        team_cfg: TeamConfig,
        estimator: EstimatorPort,
        team: TeamPort,
        scene: Scene,
        seed: int,
        episode_id: str,
    ) -> None:
        self.cfg, self.team_cfg, self.estimator, self.team, self.scene = cfg, team_cfg, estimator, team, scene
        self.state = EpisodeRun.prepare(cfg, scene, seed, episode_id)
        self.steps = Episode(cfg, estimator, _NoPlanner(), scene, self.state)  # type: ignore[arg-type]
        self.ids = robot_ids(episode_id, team_cfg.robots)
        self.gone = {self.ids[i]: k for i, k in team_cfg.leave}
        self.poses: dict[str, tuple[float, float, float]] = {}
        self.plans: dict[str, dict[str, Any]] = {}
        #: the robots that plan together on this target (None: all of ``ids``); set per step by a
        #: several-target run (``sim.team_targets``)
        self.team_names: tuple[str, ...] | None = None

    def start(self) -> None:
        """Fresh estimator and map, the bootstrap fixes."""
        if self.cfg.registration.mode == "on":
            raise SimConfigError("a team episode fuses at the belief's pose: registration must be off")
        self.estimator.start_episode(self.state.episode_id)
        self.team.start_episode(self.state.episode_id, self.ids)
        self.steps.bootstrap()

    def run(self) -> EpisodeResult:
        run = self.state
        self.start()
        self.poses = self._start_poses()
        for k in range(self.cfg.episode.iterations + 1):
            run.records.append(self.iteration(k))
        return EpisodeResult(
            seed=run.seed,
            episode_id=run.episode_id,
            iterations=run.records,
            revealed_centers=run.revealed.centers().astype(np.float32),
            revealed_iteration=run.revealed.iterations(),
            labels={"robots": self.team_cfg.robots, "coordinated": self.team_cfg.coordinated},
            shape_taus_m=tuple(self.cfg.sim.shape_taus_m),
        )

    def _start_poses(self, ids: tuple[str, ...] | None = None) -> dict[str, tuple[float, float, float]]:
        """The first of ``ids`` (default: every robot) at ``Episode.start_pose``; the i-th turned by
        i x the spread about the object at t_0."""
        ids = self.ids if ids is None else ids
        x0, y0 = (float(v) for v in self.state.trajectory.state(0.0)[:2])
        bx, by, byaw = self.steps.start_pose()
        spread = self.team_cfg.start_spread_deg
        step = 2.0 * math.pi / len(ids) if spread is None else math.radians(spread)
        poses = {ids[0]: (bx, by, byaw)}
        for i, r in enumerate(ids[1:], start=1):
            c, s_ = math.cos(step * i), math.sin(step * i)
            dx, dy = bx - x0, by - y0
            poses[r] = (x0 + c * dx - s_ * dy, y0 + s_ * dx + c * dy, float(wrap_angle(byaw + step * i)))
        return poses

    def _requests(self, k: int, here: list[str], alone: bool = False) -> dict[str, PlanRequest]:
        """Step k's requests: ``Episode.plan_request`` per robot, naming the team when coordinated
        (``alone``: never)."""
        names = self.ids if self.team_names is None else self.team_names
        several = len(self.ids) > 1
        joint = self.team_cfg.coordinated and len(names) > 1 and not alone
        out = {}
        for r in here:
            self.state.robot = self.poses[r]
            req = self.steps.plan_request(k)
            target_id = self.state.episode_id if several else None
            out[r] = dataclasses.replace(req, team=names if joint else (), target_id=target_id)
        return out

    def iteration(self, k: int, here: list[str] | None = None) -> dict[str, Any]:
        """``Episode.iteration`` for the team: every present robot (``here``, default: those not gone)
        plans, moves and is fused."""
        run, t_k = self.state, k * self.cfg.episode.dt_s
        if here is None:
            here = [r for r in self.ids if self.gone.get(r, k + 1) > k]
        timing: dict[str, float] = {}
        if k > 0:
            with timed(timing, "plan"):
                results = self.team.plan(self._requests(k, here))
            for r in here:
                run.robot = self.poses[r]
                self.plans[r] = self.steps.execute(results[r])
                self.poses[r] = run.robot
        first = here[0]
        run.robot = self.poses[first]
        state = self.steps.place_world(t_k)
        with timed(timing, "estimate"):
            m = self.steps.measure(t_k)
            belief = self.estimator.belief_at(t_k)
        views = [self._observe(k, r, state, m, belief, timing) for r in here]
        obs, last = views[0], views[-1]
        obs.n_depth_points = sum(v.n_depth_points for v in views)
        obs.completeness = run.revealed.completeness(run.gt_voxels)
        obs.completeness_estimated, obs.completeness_aligned = (
            last.completeness_estimated,
            last.completeness_aligned,
        )
        with timed(timing, "shape"):
            obs.shape = run.shape.score(run.estimated)
        run.robot, run.plan_info = self.poses[first], self.plans.get(first, {})
        record = self.steps.record(obs)
        record["robots"] = [
            {
                "robot_id": r,
                "robot_pose": list(self.poses[r]),
                "present": r in here,
                **(self.plans.get(r, {}) if r in here else {}),
            }
            for r in self.ids
        ]
        return record

    def _observe(
        self, k: int, robot_id: str, state: Any, m: Any, belief: Any, timing: dict[str, float]
    ) -> Observation:
        """One robot's frame at t_k: rendered, fused into the shared map, scored (``Episode``'s steps)."""
        run, t_k = self.state, k * self.cfg.episode.dt_s
        self.scene.world.set_robot_pose(*self.poses[robot_id])
        with timed(timing, "render"):
            T_world_cam, depth = self.steps.render()
        with timed(timing, "fuse"):
            frame = DepthFrame(t_s=t_k, depth_m=depth, K=self.cfg.camera.K, T_world_cam=T_world_cam, seq=k)
            outcome = self.team.integrate(robot_id, frame)
        obs = Observation(k, t_k, state, m, belief, T_world_cam, depth, outcome, timing)
        with timed(timing, "metric"):
            points_cam = backproject_depth(depth, self.cfg.camera)
            points_true = self.steps.place_true(obs, points_cam)
            self.steps.score_estimated(obs, points_cam)
        run.shape.add_true(points_true)
        return obs
