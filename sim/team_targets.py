"""Several robots, several moving objects: which robot serves which target (``docs/multi-robot.md``).

K targets, each with its own trajectory, measurement stream and depth noise from the seed (target 0
takes the episode seed itself, target j > 0 a seed derived from it), its own estimator track and its
own map; target j starts ``target_spacing_m`` x j along world x from where target 0 starts. R >= K
robots: robot i starts beside target order[i mod K], ``order`` a permutation of the targets drawn from
the seed (robots beside one target spread about it as in ``sim.team_episode``). Each step the robots
are assigned to targets:

* ``assignment = "hungarian"``: by expected gain, ``planner.assignment.reassign`` (the Hungarian
  method; kept while every target's state -- active, complete, lost -- is the one it was made for).
  The gain of robot r on target j is the expected score of r's own plan on j's map, 0 when none of its
  candidates is reachable this step;
* ``assignment = "fixed"``: robot i serves target i mod K for the whole episode.

The robots serving one target plan as one team on its map (``sim.team_episode``'s requests, through
that target's ``LocalTeam``); a robot without a target (every target complete or lost) stays put. Each
robot's depth frame shows the target it serves only (one object in the simulated world, placed at
that target's true state for its robots' renders): the targets start farther apart than the depth
camera's range, so a frame rarely holds both anyway. A target without a robot this step keeps its
reconstruction (its record repeats the previous scores).

Records: per iteration the mean over the targets of the completeness curves and of the shape scores
(so ``mean_completeness`` and ``mean_fscore`` of the run are the mean of the targets' areas under
their curves), ``targets`` (each target's own record) and ``assignment`` (robot -> target, the gain
matrix when one was computed, the states and the reason). The result's revealed voxels (the PLY
reconstruction of a report) are target 0's. In process only.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from planner.assignment import UNASSIGNED, Assignment, ReassignConfig, TargetStatus, reassign, target_states
from sim.episode import EpisodeResult, Scene, _rng
from sim.settings import SystemConfig
from sim.team_episode import TeamConfig, _TeamRun, robot_ids
from sim.team_local import LocalTeam

_STREAM_TEAM_START = 11  # which target each robot starts beside
_STREAM_TARGET_SEED = 12  # the seeds of targets 1..K-1
#: ``Episode.execute``'s record fields: an idle target's record has none of them
_PLAN_KEYS = (
    "chosen_pose",
    "chosen_index",
    "expected_score",
    "degraded",
    "degraded_reason",
    "policy",
    "n_samples",
    "n_feasible",
    "reachable",
    "planner_timing_ms",
)


def target_seed(seed: int, j: int) -> int:
    """Target j's seed: the episode's for j = 0, else one drawn from (seed, j)."""
    if j == 0:
        return seed
    return int(np.random.SeedSequence([seed, _STREAM_TARGET_SEED, j]).generate_state(1)[0])


class _Offset:
    """A trajectory moved by (dx_m, dy_m)."""

    def __init__(self, base: Any, dx_m: float, dy_m: float) -> None:
        self.base, self.kind = base, getattr(base, "kind", "offset")
        self._d = np.array([dx_m, dy_m, 0.0, 0.0, 0.0])

    def state(self, t_s: float) -> np.ndarray:
        """(x_m, y_m, vx_mps, vy_mps, yaw_rad), shape (5,)."""
        return np.asarray(self.base.state(t_s), dtype=float) + self._d


def gain_of(result: Any) -> float:
    """A plan's expected gain: its expected score when a candidate is reachable this step, else 0."""
    score = float(result.expected_score)
    feasible = any(bool(c.feasible) for c in result.candidates)
    return score if feasible and np.isfinite(score) else 0.0


class _TargetsRun:
    """One episode of R robots and K targets: a ``_TeamRun`` per target sharing the robots' poses."""

    def __init__(
        self, cfg: SystemConfig, team_cfg: TeamConfig, scene: Scene, seed: int, episode_id: str
    ) -> None:
        from sim.local import LocalEstimator

        self.cfg, self.team_cfg, self.seed, self.episode_id = cfg, team_cfg, seed, episode_id
        self.ids = robot_ids(episode_id, team_cfg.robots)
        self.rcfg = ReassignConfig(team_cfg.complete_frontier_voxels, team_cfg.lost_cov_trace_m2)
        self.targets: list[_TeamRun] = []
        self.ports: list[LocalTeam] = []
        for j in range(team_cfg.targets):
            estimator = LocalEstimator(cfg.estimator)
            port = LocalTeam(cfg.map, cfg.planner, estimator.belief_at)
            tid = f"{episode_id}-t{j}"
            run = _TeamRun(cfg, team_cfg, estimator, port, scene, target_seed(seed, j), tid)
            run.ids = self.ids
            moved = _Offset(run.state.trajectory, j * team_cfg.target_spacing_m, 0.0)
            run.state.trajectory = moved
            run.state.measurements.trajectory = moved
            self.targets.append(run)
            self.ports.append(port)
        shared: dict[str, tuple[float, float, float]] = {}
        self.plans: dict[str, dict[str, Any]] = {}
        for t in self.targets:
            t.poses, t.plans = shared, self.plans
        self.poses = shared
        self.current: Assignment | None = None
        self.states: tuple[str, ...] | None = None

    def run(self) -> EpisodeResult:
        for t in self.targets:
            t.start()
        self._start_poses()
        records = []
        for k in range(self.cfg.episode.iterations + 1):
            records.append(self.iteration(k))
        first = self.targets[0].state
        return EpisodeResult(
            seed=self.seed,
            episode_id=self.episode_id,
            iterations=records,
            revealed_centers=first.revealed.centers().astype(np.float32),
            revealed_iteration=first.revealed.iterations(),
            labels={"robots": self.team_cfg.robots, "targets": self.team_cfg.targets},
            shape_taus_m=tuple(self.cfg.sim.shape_taus_m),
        )

    def _start_poses(self) -> None:
        """Robot i beside target order[i mod K] (``order`` a permutation drawn from the seed), spread
        about it with the others there."""
        K = len(self.targets)
        order = _rng(self.seed, _STREAM_TEAM_START).permutation(K)  # R >= K: every target has a robot
        self.start_of = [int(order[i % K]) for i in range(len(self.ids))]
        for j, t in enumerate(self.targets):
            mine = tuple(r for r, s in zip(self.ids, self.start_of, strict=True) if s == j)
            if mine:
                self.poses.update(t._start_poses(mine))

    def _statuses(self, t_s: float) -> list[TargetStatus]:
        out = []
        for t, port in zip(self.targets, self.ports, strict=True):
            trace = float(np.trace(t.estimator.belief_at(t_s).position_cov))
            out.append(TargetStatus(port.frontier_voxels(), trace))
        return out

    def _gain(self, k: int) -> np.ndarray:
        """(R, K): every robot's own plan on every target's map at step k (``gain_of``)."""
        G = np.zeros((len(self.ids), len(self.targets)))
        for j, (t, port) in enumerate(zip(self.targets, self.ports, strict=True)):
            requests = t._requests(k, list(self.ids), alone=True)
            for i, r in enumerate(self.ids):
                G[i, j] = gain_of(port.plan({r: requests[r]})[r])
        return G

    def assign(self, k: int) -> dict[str, Any]:
        """Step k's assignment (``self.current``) and its record."""
        K, R = len(self.targets), len(self.ids)
        if self.team_cfg.assignment == "fixed":
            self.current = Assignment(tuple(i % K for i in range(R)), 0.0, "fixed")
            return {"target_of": list(self.current.target_of), "method": "fixed"}
        statuses = self._statuses((k - 1) * self.cfg.episode.dt_s)
        states = target_states(statuses, self.rcfg)
        G = None
        if self.current is None or self.states != states:
            G = self._gain(k)
        gain = G if G is not None else np.zeros((R, K))
        self.current, self.states, reason = reassign(self.current, self.states, gain, statuses, self.rcfg)
        return {
            "target_of": list(self.current.target_of),
            "method": self.current.method,
            "value": float(self.current.value),
            "states": list(states),
            "frontier_voxels": [s.frontier_voxels for s in statuses],
            "position_cov_trace_m2": [s.position_cov_trace_m2 for s in statuses],
            "reason": reason,
            "gain": None if G is None else G.tolist(),
        }

    def iteration(self, k: int) -> dict[str, Any]:
        """Assign (k > 0), then every target's step with the robots serving it."""
        info = self.assign(k) if k > 0 else {"target_of": list(self.start_of), "method": "start"}
        target_of = info["target_of"]
        records = []
        for j, t in enumerate(self.targets):
            team = tuple(r for r, s in zip(self.ids, target_of, strict=True) if s == j)
            t.team_names = team
            if team:
                records.append(t.iteration(k, list(team)))
                t.state.records.append(records[-1])
            else:
                records.append(self._idle(t, k))
        idle = [r for r, s in zip(self.ids, target_of, strict=True) if s == UNASSIGNED]
        record = mean_record(records)
        record["targets"] = records
        record["assignment"] = {**info, "idle": idle}
        return record

    def _idle(self, t: _TeamRun, k: int) -> dict[str, Any]:
        """A target no robot serves at step k: its fixes still go in; nothing new is seen."""
        t_k = k * self.cfg.episode.dt_s
        state = t.steps.place_world(t_k)
        m = t.steps.measure(t_k)
        belief = t.estimator.belief_at(t_k)
        prev = t.state.records[-1] if t.state.records else {}
        rec = copy.deepcopy({key: v for key, v in prev.items() if key not in _PLAN_KEYS})  # no plan this step
        rec.update(
            timing_ms={},
            iteration=k,
            t_s=t_k,
            object_state=list(state),
            measurement=None if m is None else [m.t_s, float(m.xy[0]), float(m.xy[1])],
            belief_mean=[float(v) for v in belief.mean],
            belief_cov=[[float(v) for v in row] for row in belief.cov],
            n_depth_points=0,
            robots=[],
        )
        t.state.records.append(rec)
        return rec


def mean_record(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Target 0's record with the completeness fields and the shape scores averaged over the targets."""
    out = {key: value for key, value in records[0].items() if key != "robots"}
    for key in ("completeness", "completeness_estimated", "completeness_aligned"):
        out[key] = float(np.mean([r[key] for r in records]))
    out["n_depth_points"] = int(sum(r["n_depth_points"] for r in records))
    out["shape"] = {frame: _mean_shape([r["shape"][frame] for r in records]) for frame in records[0]["shape"]}
    out["robots"] = [robot for r in records for robot in r.get("robots", []) if robot.get("present")]
    return out


def _mean_shape(scores: list[dict[str, Any]]) -> dict[str, Any]:
    """The mean of the targets' shape scores (lists element-wise; a distance None when any is None)."""
    out: dict[str, Any] = {}
    for key, value in scores[0].items():
        values = [s[key] for s in scores]
        if isinstance(value, list):
            out[key] = [float(v) for v in np.mean(np.asarray(values, dtype=float), axis=0)]
        elif any(v is None for v in values):
            out[key] = None
        else:
            out[key] = float(np.mean(values)) if key != "n_points" else int(sum(values))
    return out


def run_targets(
    cfg: SystemConfig, team_cfg: TeamConfig, scene: Scene, seed: int, episode_id: str
) -> EpisodeResult:
    """One episode of ``team_cfg.robots`` robots and ``team_cfg.targets`` targets (module docstring)."""
    return _TargetsRun(cfg, team_cfg, scene, seed, episode_id).run()
