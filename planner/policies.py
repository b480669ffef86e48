"""The viewpoint-selection policies the paper compares, as one registry: adding a policy is one entry
(plus its ``Policy`` name). Candidates, reachability and the map are shared; a policy says whether it
scores candidates, which belief it plans around, which object poses it scores against, and how it
selects. Every selector returns an index into the candidate list.

Ties are broken deterministically by the least robot travel (``reachability.travel_cost``), then by
the lower index.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from planner.config import Policy

#: Distances to the predicted centre closer than this (m) count as equal for ``tracking``.
TRACKING_TIE_M = 1e-9


@dataclass(frozen=True, eq=False)
class Selection:
    """What a selector may look at: ``scores`` (n,) (nan where not scored), the boolean mask ``allowed``
    (n,), ``travel`` (n,) robot travel cost, candidate positions ``xy`` (n, 2), the basis belief's
    centre ``center_xy`` (2,), and the plan's random generator."""

    scores: np.ndarray
    allowed: np.ndarray
    travel: np.ndarray
    xy: np.ndarray
    center_xy: np.ndarray
    rng: np.random.Generator


Selector = Callable[[Selection], int]


@dataclass(frozen=True)
class PolicySpec:
    """One policy. ``scores``: PB-NBV scores the candidates (and so needs the clustered map);
    ``basis``: the belief candidates and samples come from (predicted to execution time, or current);
    ``poses``: object poses scored against (N samples of the basis, its mean alone, or none);
    ``sample_suffix``: experiments accept ``NAME<N>`` for N samples; ``help``: one line."""

    name: str
    scores: bool
    basis: Literal["predicted", "current"]
    poses: Literal["samples", "mean", "none"]
    select: Selector
    help: str
    sample_suffix: bool = False


def _least_travel(candidates: np.ndarray, travel: np.ndarray) -> int:
    return int(candidates[np.argmin(travel[candidates])])  # first minimum -> lower index


def select_best(scores: np.ndarray, allowed: np.ndarray, travel: np.ndarray) -> int:
    """argmax of ``scores`` (n,) over the boolean mask ``allowed`` (n,); equal scores -> least travel."""
    idx = np.flatnonzero(allowed)
    best = np.max(scores[idx])
    return _least_travel(idx[scores[idx] == best], travel)


def select_tracking(xy: np.ndarray, center_xy: np.ndarray, allowed: np.ndarray, travel: np.ndarray) -> int:
    """The allowed candidate (xy (n, 2)) closest to the predicted object centre; ties -> least travel."""
    idx = np.flatnonzero(allowed)
    dist = np.hypot(xy[idx, 0] - center_xy[0], xy[idx, 1] - center_xy[1])
    return _least_travel(idx[dist <= dist.min() + TRACKING_TIE_M], travel)


def select_random(allowed: np.ndarray, rng: np.random.Generator) -> int:
    """Uniform choice over the allowed candidates."""
    idx = np.flatnonzero(allowed)
    return int(idx[rng.integers(idx.size)])


def _best(s: Selection) -> int:
    return select_best(s.scores, s.allowed, s.travel)


def _tracking(s: Selection) -> int:
    return select_tracking(s.xy, s.center_xy, s.allowed, s.travel)


def _random(s: Selection) -> int:
    return select_random(s.allowed, s.rng)


_SPECS = (
    PolicySpec("mc", True, "predicted", "samples", _best,
               "expected score over N samples of the predictive belief (the method)", sample_suffix=True),
    PolicySpec("mean", True, "predicted", "mean", _best, "score once at the predictive mean"),
    PolicySpec("nonpredictive", True, "current", "samples", _best,
               "the mc pipeline applied to the current belief (no propagation)"),
    PolicySpec("tracking", False, "predicted", "none", _tracking,
               "feasible candidate closest to the predicted position, no scoring"),
    PolicySpec("random", False, "predicted", "none", _random, "uniform over feasible candidates"),
)  # fmt: skip

#: Every policy by name, in the order the paper lists them.
POLICIES: dict[str, PolicySpec] = {spec.name: spec for spec in _SPECS}

if set(POLICIES) != {p.value for p in Policy}:  # the config's Policy names and the registry must agree
    raise RuntimeError(
        f"planner.policies: registry {sorted(POLICIES)} != Policy {sorted(p.value for p in Policy)}"
    )

#: Which policies score candidates with the PB-NBV score (and so need the clustered map).
SCORED = frozenset(Policy(name) for name, spec in POLICIES.items() if spec.scores)


def policy_names() -> tuple[str, ...]:
    """The names of every policy, in registry order (what configs, the wire and help texts accept)."""
    return tuple(POLICIES)


def policy_spec(policy: Policy | str) -> PolicySpec:
    """The registry entry of ``policy`` (``ConfigError`` for an unknown name)."""
    return POLICIES[Policy.parse(policy).value]


def policy_help() -> str:
    """One line per policy, ``name: what it does`` (for command-line help)."""
    return "; ".join(f"{spec.name}: {spec.help}" for spec in _SPECS)
