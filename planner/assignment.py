"""Which robot serves which target: R robots, K targets, the expected gain of every (robot, target)
pair from the robot's best single plan on that target's map (``docs/multi-robot.md``).

The problem: every robot serves one target; when R >= K every target gets at least one robot, when
R < K every robot gets its own target (the other targets wait). The value of an assignment is the
sum over targets of the team's value there: ``team_value(k, robots)`` -- the joint planner's score
of that team on target k -- or, without one, the robots' single gains added up.

* ``assign_optimal``: the K leads by the Hungarian method (``scipy.optimize.linear_sum_assignment``)
  over R robots x (K lead slots + R - K free slots worth each robot's best single gain), which is the
  exact optimum for added-up values; then every robot not leading moves to the target where its
  MARGINAL team value is highest (greedy, best pair first). Exact for added-up values.
* ``assign_greedy``: the best remaining (robot, uncovered target) pair first, then the same marginals.
* ``assign_brute_force``: every admissible map, for the comparisons.

``reassign`` decides, as a pure function of the inputs, whether to keep the current assignment.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from planner.errors import ConfigError, InvalidInputError

#: A robot serving no target (R < K leaves none idle; no active target leaves every robot idle).
UNASSIGNED = -1

#: Value of a team (robot indices) on target k.
TeamValue = Callable[[int, tuple[int, ...]], float]


@dataclass(frozen=True)
class Assignment:
    """``target_of[r]`` the target index robot r serves (``UNASSIGNED``: none), the assignment's value,
    and the method that made it."""

    target_of: tuple[int, ...]
    value: float
    method: str

    def team(self, k: int) -> tuple[int, ...]:
        """The robots serving target k, in robot order."""
        return tuple(r for r, t in enumerate(self.target_of) if t == k)


def check_gain(gain: object) -> np.ndarray:
    """The (R, K) gain matrix, finite, R >= 1 and K >= 1 (``InvalidInputError`` otherwise)."""
    G = np.asarray(gain, dtype=float)
    if G.ndim != 2 or G.shape[0] < 1 or G.shape[1] < 1 or not np.all(np.isfinite(G)):
        raise InvalidInputError(
            f"gain must be a finite (robots, targets) array with both >= 1, got {G.shape}"
        )
    return G


def _additive(G: np.ndarray) -> TeamValue:
    return lambda k, team: float(sum(G[r, k] for r in team))


def value_of(target_of: Sequence[int], K: int, team_value: TeamValue) -> float:
    """Sum over targets of the value of the team serving it."""
    teams = [tuple(r for r, t in enumerate(target_of) if t == k) for k in range(K)]
    return float(sum(team_value(k, team) for k, team in enumerate(teams) if team))


def _add_extras(target_of: list[int], K: int, team_value: TeamValue) -> None:
    """Every robot still unassigned joins the target of its highest marginal team value, best
    (robot, target) pair first; ties to the lower robot, then target index."""
    while UNASSIGNED in target_of:
        best: tuple[float, int, int] | None = None
        for r in (i for i, t in enumerate(target_of) if t == UNASSIGNED):
            for k in range(K):
                team = tuple(i for i, t in enumerate(target_of) if t == k)
                gain = team_value(k, tuple(sorted((*team, r)))) - team_value(k, team)
                if best is None or gain > best[0]:
                    best = (gain, r, k)
        assert best is not None
        target_of[best[1]] = best[2]


def assign_optimal(gain: object, team_value: TeamValue | None = None) -> Assignment:
    """Hungarian leads (exact for added-up values), then the others by marginal team value."""
    G = check_gain(gain)
    R, K = G.shape
    value = team_value if team_value is not None else _additive(G)
    target_of = [UNASSIGNED] * R
    if R <= K:
        rows, cols = linear_sum_assignment(G, maximize=True)
        for r, k in zip(rows, cols, strict=True):
            target_of[int(r)] = int(k)
    else:  # K lead slots, R - K free slots worth each robot's best single gain
        free = np.repeat(G.max(axis=1, keepdims=True), R - K, axis=1)
        rows, cols = linear_sum_assignment(np.hstack([G, free]), maximize=True)
        for r, k in zip(rows, cols, strict=True):
            if k < K:
                target_of[int(r)] = int(k)
        _add_extras(target_of, K, value)
    return Assignment(tuple(target_of), value_of(target_of, K, value), "hungarian")


def assign_greedy(gain: object, team_value: TeamValue | None = None) -> Assignment:
    """The best (robot, uncovered target) pair first until min(R, K) pairs, then the marginals."""
    G = check_gain(gain)
    R, K = G.shape
    value = team_value if team_value is not None else _additive(G)
    target_of = [UNASSIGNED] * R
    masked = G.copy()
    for _ in range(min(R, K)):
        r, k = np.unravel_index(int(np.argmax(masked)), masked.shape)
        target_of[int(r)] = int(k)
        masked[r, :] = -np.inf
        masked[:, k] = -np.inf
    _add_extras(target_of, K, value)
    return Assignment(tuple(target_of), value_of(target_of, K, value), "greedy")


def assign_brute_force(gain: object, team_value: TeamValue | None = None) -> Assignment:
    """The best of every admissible map (module docstring): K^R maps, small cases only."""
    G = check_gain(gain)
    R, K = G.shape
    value = team_value if team_value is not None else _additive(G)
    best: tuple[float, tuple[int, ...]] = (-math.inf, ())
    for target_of in itertools.product(range(K), repeat=R):
        covered = len(set(target_of))
        if covered != min(R, K):  # R >= K: every target served; R < K: every robot alone
            continue
        v = value_of(target_of, K, value)
        if v > best[0]:
            best = (v, target_of)
    return Assignment(best[1], best[0], "brute force")


@dataclass(frozen=True)
class ReassignConfig:
    """A target's map is complete when it has at most ``complete_frontier_voxels`` frontier voxels; its
    belief is lost when the trace of its position covariance exceeds ``lost_cov_trace_m2``."""

    complete_frontier_voxels: int = 0
    lost_cov_trace_m2: float = 1.0

    def __post_init__(self) -> None:
        n = self.complete_frontier_voxels
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ConfigError(f"complete_frontier_voxels: expected an integer >= 0, got {n!r}")
        tr = self.lost_cov_trace_m2
        if isinstance(tr, bool) or not isinstance(tr, int | float) or not (math.isfinite(tr) and tr > 0):
            raise ConfigError(f"lost_cov_trace_m2: expected a finite number > 0, got {tr!r}")


@dataclass(frozen=True)
class TargetStatus:
    """What the assignment reads of a target: its map's frontier voxel count and the trace of its
    belief's position covariance (m²)."""

    frontier_voxels: int
    position_cov_trace_m2: float


def target_states(statuses: Sequence[TargetStatus], cfg: ReassignConfig) -> tuple[str, ...]:
    """``"active"``, ``"complete"`` (map done) or ``"lost"`` (belief degraded) per target; lost wins."""
    out = []
    for s in statuses:
        if not (math.isfinite(s.position_cov_trace_m2) and s.position_cov_trace_m2 <= cfg.lost_cov_trace_m2):
            out.append("lost")
        elif s.frontier_voxels <= cfg.complete_frontier_voxels:
            out.append("complete")
        else:
            out.append("active")
    return tuple(out)


def reassign(
    current: Assignment | None,
    previous_states: Sequence[str] | None,
    gain: object,
    statuses: Sequence[TargetStatus],
    cfg: ReassignConfig,
    team_value: TeamValue | None = None,
) -> tuple[Assignment, tuple[str, ...], str]:
    """(assignment, target states, reason): keep ``current`` while the targets' states are those it
    was made for (``previous_states``) and it has one entry per robot; otherwise assign anew over the
    ACTIVE targets only (complete and lost targets get no robot). Reason "" when kept."""
    G = check_gain(gain)
    R, K = G.shape
    if len(statuses) != K:
        raise InvalidInputError(f"{len(statuses)} target statuses for {K} targets in gain")
    states = target_states(statuses, cfg)
    if current is not None and previous_states is not None and len(current.target_of) == R:
        if tuple(previous_states) == states:
            return current, states, ""
    changed = [f"target {k} {s}" for k, s in enumerate(states) if previous_states and previous_states[k] != s]
    reason = "; ".join(changed) if changed else "no assignment for these robots yet"
    active = [k for k, s in enumerate(states) if s == "active"]
    if not active:
        return Assignment((UNASSIGNED,) * R, 0.0, "none active"), states, reason + "; no active target"
    sub_value = None if team_value is None else (lambda j, team: team_value(active[j], team))
    sub = assign_optimal(G[:, active], sub_value)
    target_of = tuple(active[t] if t != UNASSIGNED else UNASSIGNED for t in sub.target_of)
    return Assignment(target_of, sub.value, sub.method), states, reason
