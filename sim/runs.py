"""One run of an experiment: its picklable spec, the record of a run that failed, and the work
function an executor calls in a worker (``run_one_safely``).

Apart from ``sim.experiments`` (the grid) so that the executors, which call the work function, and the
grid, which hands runs to the executors, import it and not each other.
"""

from __future__ import annotations

import dataclasses
import logging
import traceback
from dataclasses import dataclass, field
from typing import Any

from sim.settings import SystemConfig, system_config_from_mapping

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunSpec:
    """One episode of an experiment (picklable). ``config`` is the plain data written into the
    results; ``system`` the same config parsed, when the grid already parsed it (``plan_runs`` does,
    once per setting and method), so a run never parses it again."""

    index: int
    setting: str
    method: str
    seed: int
    config: dict[str, Any]
    system: SystemConfig | None = field(default=None, compare=False, repr=False)
    #: a team of robots (``sim.team_episode.TeamConfig`` fields; a setting's ``team`` table); None: one robot
    team: dict[str, Any] | None = None

    def system_config(self) -> SystemConfig:
        """The parsed config (``system``, or ``config`` parsed now)."""
        return self.system if self.system is not None else system_config_from_mapping(self.config)


@dataclass(frozen=True)
class FailedRun:
    """A run that raised: kept (with its traceback) so that one broken episode does not discard the
    rest of a long experiment, and reported next to the results."""

    run: int
    setting: str
    method: str
    seed: int
    error: str
    traceback: str

    def to_record(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def run_one(spec: RunSpec) -> Any:
    """Run one episode in this process (the pool's work function); returns its ``EpisodeResult``."""
    from sim.episode import make_scene, run_episode
    from sim.local import local_ports

    cfg = spec.system_config()
    if spec.team is not None:
        return _run_team(spec, cfg)
    estimator, planner = local_ports(cfg.estimator, cfg.map, cfg.planner, cfg.registration)
    scene = make_scene(cfg)
    try:
        result = run_episode(
            cfg, estimator, planner, seed=spec.seed, episode_id=f"run-{spec.index}", scene=scene
        )
    finally:
        scene.close()
    result.labels = {"run": spec.index, "setting": spec.setting, "method": spec.method, "config": spec.config}
    return result


def _run_team(spec: RunSpec, cfg: Any) -> Any:
    """A team run (``sim.team_episode``) in process."""
    from sim.episode import make_scene
    from sim.local import LocalEstimator
    from sim.team_episode import run_team_episode, team_from_table
    from sim.team_local import LocalTeam

    team_cfg = team_from_table(spec.team)
    estimator = LocalEstimator(cfg.estimator)
    team = LocalTeam(cfg.map, cfg.planner, estimator.belief_at)
    scene = make_scene(cfg)
    try:
        if team_cfg.targets > 1:  # a port per target, built there
            from sim.team_targets import run_targets

            result = run_targets(cfg, team_cfg, scene, spec.seed, f"run-{spec.index}")
        else:
            result = run_team_episode(
                cfg, team_cfg, estimator, team, seed=spec.seed, episode_id=f"run-{spec.index}", scene=scene
            )
    finally:
        scene.close()
    labels = {"run": spec.index, "setting": spec.setting, "method": spec.method, "config": spec.config}
    result.labels = {**labels, "team": spec.team}
    return result


def run_one_safely(spec: RunSpec) -> tuple[int, Any]:
    """``(spec.index, EpisodeResult or FailedRun)``: the pool's work function."""
    try:
        return spec.index, run_one(spec)
    except Exception as exc:  # any failure of one episode is reported, not fatal to the experiment
        log.error(
            "run %d (%s, %s, seed %d) failed: %s", spec.index, spec.setting, spec.method, spec.seed, exc
        )
        return spec.index, FailedRun(
            spec.index,
            spec.setting,
            spec.method,
            spec.seed,
            f"{type(exc).__name__}: {exc}",
            traceback.format_exc(),
        )
