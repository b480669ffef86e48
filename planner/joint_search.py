"""Choosing one candidate per robot on a ``JointProblem``: the sequential greedy the planner runs, and
the exhaustive search it is measured against on small cases (``docs/multi-robot.md``).

Both use the same joint score (``joint_score``: marginal scores summed in the planning order) and the
same separation rules, so the greedy's tuple is always inside the exhaustive search's space and the
exhaustive optimum bounds it from above.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from planner.joint_score import JointProblem, paths_to
from planner.policies import select_best

#: A robot left without a selectable candidate (the planner gives it the fallback move).
BLOCKED = -1


def gain_order(problem: JointProblem) -> tuple[int, ...]:
    """Robots by their best single expected score over what they may select, highest first; robots
    with nothing selectable last; equal scores keep the robots' order."""
    plain = problem.terms.plain_scores()
    best = [
        float(np.max(plain[problem.allowed[r]])) if problem.allowed[r].any() else -np.inf
        for r in range(problem.n_robots)
    ]
    return tuple(sorted(range(problem.n_robots), key=lambda r: -best[r]))


def joint_score(problem: JointProblem, order: Sequence[int], choice: Sequence[int]) -> float:
    """Joint expected score of candidates ``choice[p]`` for robots ``order[p]``: each view's score with
    the frontier its predecessors see removed, summed (``BLOCKED`` entries contribute nothing)."""
    total, taken = 0.0, list[int]()
    for c in choice:
        if c == BLOCKED:
            continue
        total += float(problem.terms.marginal_scores(problem.observed(taken))[c])
        taken.append(c)
    return total


def greedy(
    problem: JointProblem, order: Sequence[int] | None = None
) -> tuple[tuple[int, ...], tuple[int, ...], float]:
    """Sequential greedy: (order, choice per order position (``BLOCKED`` where nothing is selectable),
    joint score). Each robot takes the best marginal score among its clear candidates, ties to the
    least travel. Once a robot is blocked the rest are ``BLOCKED`` too: the fallback move is not a
    candidate (``JointPlanner`` handles it; the measurements skip such instances)."""
    order = tuple(gain_order(problem) if order is None else order)
    choice: list[int] = []
    for r in order:
        if any(c == BLOCKED for c in choice):  # the planner's fallback is not a candidate: stop here
            choice.append(BLOCKED)
            continue
        mask = problem.selectable(order, choice)
        if not mask.any():
            choice.append(BLOCKED)
            continue
        marginal = problem.terms.marginal_scores(problem.observed(choice))
        choice.append(select_best(marginal, mask, problem.travel[r]))
    return order, tuple(choice), joint_score(problem, order, choice)


def brute_force(problem: JointProblem, order: Sequence[int]) -> tuple[tuple[int, ...] | None, float]:
    """The tuple (choice per position of ``order``) of the highest joint score over EVERY tuple that
    keeps the separation rules, and that score; (None, -inf) when no tuple does. Cost C^(R-1)
    vectorized marginal evaluations: small cases only."""
    best: list[tuple[float, tuple[int, ...]]] = []

    def search(prefix: list[int], so_far: float) -> None:
        mask = problem.selectable(order, prefix)
        if not mask.any():
            return
        marginal = problem.terms.marginal_scores(problem.observed(prefix))
        if len(prefix) == len(order) - 1:
            idx = np.flatnonzero(mask)
            c = int(idx[np.argmax(marginal[idx])])
            if not best or so_far + marginal[c] > best[0][0]:
                best[:] = [(so_far + float(marginal[c]), (*prefix, c))]
            return
        for k in np.flatnonzero(mask):
            search([*prefix, int(k)], so_far + float(marginal[k]))

    search([], 0.0)
    if not best:
        return None, -np.inf
    choice = best[0][1]
    return choice, joint_score(problem, order, choice)


def exhaustive(problem: JointProblem, order: Sequence[int]) -> tuple[tuple[int, ...] | None, float]:
    """``brute_force`` the plain way -- every tuple of C^R, scored one by one with ``joint_score`` --
    to check the pruned search (tiny cases only)."""
    import itertools

    top: tuple[tuple[int, ...] | None, float] = (None, -np.inf)
    tup: tuple[int, ...]
    for tup in itertools.product(range(problem.xy.shape[0]), repeat=len(order)):
        if all(problem.selectable(order, tup[:p])[tup[p]] for p in range(len(order))):
            score = joint_score(problem, order, tup)
            if score > top[1]:
                top = (tup, score)
    return top


def admissible(problem: JointProblem, order: Sequence[int], choice: Sequence[int]) -> bool:
    """Whether every ``choice[p]`` keeps the separation rules and is allowed for robot ``order[p]``."""
    return all(bool(problem.selectable(order, choice[:p])[choice[p]]) for p in range(len(choice)))


def values_at(
    problem: JointProblem, order: Sequence[int], choice: Sequence[int], p: int
) -> tuple[np.ndarray, np.ndarray]:
    """The joint score (C,) of ``choice`` with position p's candidate replaced by each candidate, and
    which replacements keep the tuple admissible (C,) bool; the other positions stay fixed."""
    terms, sep = problem.terms, problem.separation_m
    before = list(choice[:p])
    mask = problem.selectable(order, before).copy()
    start = problem.start_xy[order[p]]
    values = joint_score(problem, order, before) + terms.marginal_scores(problem.observed(before))
    n = terms.gain.shape[1]
    for q in range(p + 1, len(choice)):
        c_q = choice[q]
        if sep > 0.0:  # robot q's view must stay clear of position p's new path
            mask &= paths_to(problem.xy, start, problem.xy[c_q]) >= sep
        others = [choice[i] for i in range(q) if i != p]
        g = np.where(problem.observed(others), 0.0, terms.gain[c_q])  # (N, E_F) q's fresh gain
        fresh = g.sum() - np.einsum("cnu,nu->c", terms.seen, g)  # minus what the new view takes
        values = values + (fresh - terms.occupied[c_q].sum()) / n
    return values, mask


def improve(
    problem: JointProblem, order: Sequence[int], choice: Sequence[int], max_passes: int = 4
) -> tuple[tuple[int, ...], float]:
    """Coordinate ascent from an admissible ``choice``: each robot in turn re-chooses the candidate that
    raises the JOINT score most with the others fixed (admissible tuples only, ``values_at``), until a
    pass changes nothing or ``max_passes``. Never worse than ``choice``, never above ``brute_force``."""
    best = list(choice)
    top = joint_score(problem, order, best)
    for _ in range(max_passes):
        changed = False
        for p in range(len(best)):
            values, mask = values_at(problem, order, best, p)
            idx = np.flatnonzero(mask)
            if idx.size == 0:
                continue
            c = int(idx[np.argmax(values[idx])])
            if c != best[p] and values[c] > top + 1e-12 * max(1.0, abs(top)):
                best[p] = c
                top = joint_score(problem, order, best)
                changed = True
        if not changed:
            break
    return tuple(best), top


def _greedy_from(problem: JointProblem, order: Sequence[int], first: int) -> tuple[int, ...] | None:
    """The sequential greedy with the first robot's candidate fixed to ``first`` (None when a later
    robot is left with nothing selectable)."""
    choice = [first]
    for r in order[1:]:
        mask = problem.selectable(order, choice)
        if not mask.any():
            return None
        marginal = problem.terms.marginal_scores(problem.observed(choice))
        choice.append(select_best(marginal, mask, problem.travel[r]))
    return tuple(choice)


def refine(
    problem: JointProblem, order: Sequence[int], choice: Sequence[int], passes: int, restarts: int = 0
) -> tuple[tuple[int, ...], float]:
    """Coordinate ascent (``improve``, ``passes``) from the greedy's ``choice`` and, with ``restarts``,
    also from the greedy run again with the first robot's candidate fixed to each of its
    ``restarts`` best single-score candidates other than the greedy's: the best tuple found. The
    greedy's first robot taking its own best is what most often keeps the greedy from the optimum
    (``docs/multi-robot.md``); restarting from its runners-up removes most of that gap. Never worse
    than ``improve`` alone; ties keep the earlier tuple (the greedy's first)."""
    best, top = improve(problem, order, choice, passes)
    if restarts <= 0 or len(order) < 2:
        return best, top
    mask = problem.selectable(order, [])
    plain = problem.terms.plain_scores()
    idx = np.flatnonzero(mask)
    ranked = idx[np.argsort(-plain[idx], kind="stable")]
    for first in [int(c) for c in ranked if int(c) != choice[0]][:restarts]:
        start = _greedy_from(problem, order, first)
        if start is None:
            continue
        cand, score = improve(problem, order, start, passes)
        if score > top + 1e-12 * max(1.0, abs(top)):
            best, top = cand, score
    return best, top
