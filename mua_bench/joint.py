"""Joint planning benchmark and the greedy-vs-optimum measurements (``docs/multi-robot.md``).

* ``joint_R``: wall and CPU time of ``JointPlanner.plan`` for R = 1..4 robots on the bunny map of the
  planner benchmark (72 candidates, N = 40, every robot at a different place on the ring), next to
  the single-robot warm plan on the same maps (the target: joint <= R x single, warm p50).
* ``greedy_vs_brute_R``: on seeded random small instances (random ellipsoid maps, C candidates, N
  samples, R robots with random reach), the greedy's joint score over the exhaustive optimum's.
* ``assignment_vs_brute``: greedy and Hungarian assignments over brute force, with added-up values
  (where Hungarian is exact) and with the joint planner's team values.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from functools import partial
from typing import Any

import numpy as np

from estimator.belief import Belief
from mapping.camera import Camera
from mapping.geometry import planar_T_batch
from mua_bench.planner import _Timings, _warm_up_kernels
from mua_bench.scenes import bunny_scene, perturbed_sets, render_depth, view_on_circle
from planner.assignment import TeamValue, assign_brute_force, assign_greedy, assign_optimal, value_of
from planner.candidates import camera_poses, candidate_poses
from planner.config import PlannerConfig
from planner.ellipsoids import Ellipsoids
from planner.joint import JointPlanner
from planner.joint_score import JointProblem, ViewTerms, view_terms
from planner.joint_search import BLOCKED, brute_force, greedy, improve, refine
from planner.joint_types import JointConfig, RobotState
from planner.planner import Planner
from planner.policies import select_best
from planner.proxy import VoxelSets
from planner.reachability import feasible_mask, travel_cost
from planner.threads import single_threaded_blas

NAME = "joint"


def _random_ellipsoids(rng: np.random.Generator, n: int) -> Ellipsoids:
    centers = rng.uniform(-0.35, 0.35, (n, 3)) + np.array([0.0, 0.0, 0.45])
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    dual = np.einsum("nij,nj,nkj->nik", q, rng.uniform(0.03, 0.2, (n, 3)) ** 2, q)
    return Ellipsoids.from_dual(centers, dual)


def random_problem(
    seed: int, n_robots: int, n_candidates: int = 16, n_samples: int = 10, separation_m: float = 1.0
) -> JointProblem:
    """A seeded random small joint problem: 3-8 frontier and 2-6 occupied ellipsoids around the object,
    candidates on the ring (r_off 1.7 m), N samples of a belief with 5-20 cm position noise and random
    heading, robots at random places near the ring reaching 1-3 m per step."""
    rng = np.random.default_rng(seed)
    frontier = _random_ellipsoids(rng, int(rng.integers(3, 9)))
    occupied = _random_ellipsoids(rng, int(rng.integers(2, 7)))
    cam = Camera()
    xy, yaw = candidate_poses(np.zeros(2), 0.0, np.eye(2) * 0.01, n_candidates, 1.7, 2.0)
    T_world_cam = camera_poses(xy, yaw, cam.T_base_cam)
    sigma = rng.uniform(0.05, 0.2)
    T_world_obj = planar_T_batch(rng.normal(0.0, sigma, (n_samples, 2)), rng.normal(0.0, 0.3, n_samples))
    terms = view_terms(T_world_cam, T_world_obj, frontier, occupied, cam, 0.5)
    az = rng.uniform(-np.pi, np.pi, n_robots)
    rad = rng.uniform(1.5, 2.5, n_robots)
    poses = [
        (float(r * np.cos(a)), float(r * np.sin(a)), float(a + np.pi)) for r, a in zip(rad, az, strict=True)
    ]
    reach = rng.uniform(1.0, 3.0, n_robots)
    allowed = np.stack([feasible_mask(xy, yaw, p, v, np.pi, 1.0) for p, v in zip(poses, reach, strict=True)])
    travel = np.stack([travel_cost(xy, yaw, p) for p in poses])
    start = np.array([p[:2] for p in poses])
    return JointProblem(terms, xy, allowed, start, separation_m, travel)


def _negated(problem: JointProblem) -> JointProblem:
    """The same problem with every score negated (the marginals are linear given what is seen)."""
    t = problem.terms
    return replace(problem, terms=ViewTerms(-t.gain, t.seen, -t.occupied))


def greedy_vs_brute(n_robots: int, n_instances: int, n_candidates: int, seed0: int = 0) -> dict[str, Any]:
    """Greedy / brute-force joint score over seeded instances (those where both find a tuple and the
    optimum is positive; the rest are counted)."""
    ratios, gaps, rel, norm, ascent, blocked, nonpositive, interacting = [], [], [], [], [], 0, 0, 0
    restarted: list[float] = []
    for i in range(n_instances):
        problem = random_problem(seed0 + i, n_robots, n_candidates)
        order, choice, score = greedy(problem)
        best, top = brute_force(problem, order)
        if best is None or BLOCKED in choice:
            blocked += 1
            continue
        low = brute_force(_negated(problem), order)[1]  # the worst admissible tuple: -max of -score
        norm.append((top - score) / (top + low) if top + low > 1e-12 else 0.0)
        plain = problem.terms.plain_scores()
        alone = tuple(select_best(plain, problem.allowed[r], problem.travel[r]) for r in order)
        interacting += alone != choice  # a teammate (its view or its path) changed someone's choice
        gaps.append(top - score)
        rel.append((top - score) / max(abs(top), 1e-9))
        ascent.append((top - improve(problem, order, choice)[1]) / max(abs(top), 1e-9))
        restarted.append((top - refine(problem, order, choice, 3, 3)[1]) / max(abs(top), 1e-9))
        if top <= 0:
            nonpositive += 1
            continue
        ratios.append(score / top)
    r = np.asarray(ratios)
    g = np.asarray(gaps)
    return {
        "stage": f"greedy_vs_brute_R{n_robots}",
        "instances": n_instances,
        "candidates": n_candidates,
        "compared": len(rel),
        "exact_fraction": float(np.mean(np.asarray(rel) <= 1e-9)) if g.size else float("nan"),
        "ratio_min": float(r.min()) if r.size else float("nan"),
        "ratio_p5": float(np.percentile(r, 5)) if r.size else float("nan"),
        "ratio_median": float(np.median(r)) if r.size else float("nan"),
        "ratio_mean": float(r.mean()) if r.size else float("nan"),
        # (optimum - greedy) <= 5 % of |optimum|: defined whatever the sign of the optimum
        "within_5pct_fraction": float(np.mean(np.asarray(rel) <= 0.05)) if rel else float("nan"),
        "rel_gap_median": float(np.median(rel)) if rel else float("nan"),
        "regret_mean": float(np.mean(norm)) if norm else float("nan"),
        # greedy followed by coordinate ascent alone (``joint_search.improve``)
        "ascent_exact_fraction": float(np.mean(np.asarray(ascent) <= 1e-9)) if ascent else float("nan"),
        "ascent_within_5pct_fraction": float(np.mean(np.asarray(ascent) <= 0.05)) if ascent else float("nan"),
        # the planner's default: ascent (3 passes) from the greedy and from 3 restarts (``refine``)
        "restarts_exact_fraction": float(np.mean(np.asarray(restarted) <= 1e-9))
        if restarted
        else float("nan"),
        "restarts_within_5pct_fraction": (
            float(np.mean(np.asarray(restarted) <= 0.05)) if restarted else float("nan")
        ),
        "regret_p95": float(np.percentile(norm, 95)) if norm else float("nan"),
        "rel_gap_p95": float(np.percentile(rel, 95)) if rel else float("nan"),
        "interacting": interacting,
        "blocked_or_infeasible": blocked,
        "nonpositive_optimum": nonpositive,
    }


def _team_values(problems: list[JointProblem]) -> TeamValue:
    """team_value(k, team): the greedy joint score of ``team`` (robot indices) on problem k (a robot
    the separation blocks adds nothing)."""
    cache: dict[tuple[int, tuple[int, ...]], float] = {}

    def value(k: int, team: tuple[int, ...]) -> float:
        if (k, team) not in cache:
            p, idx = problems[k], list(team)
            sub = JointProblem(p.terms, p.xy, p.allowed[idx], p.start_xy[idx], p.separation_m, p.travel[idx])
            cache[(k, team)] = greedy(sub)[2]
        return cache[(k, team)]

    return value


def _regret(method: float, values: list[float]) -> float:
    """(optimum - method) / (optimum - worst) over every admissible assignment's value (0: optimal)."""
    top, low = max(values), min(values)
    return 0.0 if top - low <= 1e-12 * max(1.0, abs(top)) else (top - method) / (top - low)


def assignment_vs_brute(n_instances: int, seed0: int = 0) -> list[dict[str, Any]]:
    """Greedy and Hungarian against brute force on seeded (R, K), with added-up single gains (where
    Hungarian is exact) and with the joint planner's team values; normalized regret (0 = optimal)."""
    rows = []
    for R, K in ((2, 2), (3, 2), (4, 2), (3, 3), (2, 3)):
        stats: dict[str, list[float]] = {
            "greedy_add": [],
            "hung_add": [],
            "greedy_joint": [],
            "hung_joint": [],
        }
        for i in range(n_instances):
            seed = seed0 + 1000 * R + 100 * K + i
            value = _team_values([random_problem(seed * 7 + k, R, 12) for k in range(K)])
            G = np.array([[value(k, (r,)) for k in range(K)] for r in range(R)])
            maps = [m for m in itertools.product(range(K), repeat=R) if len(set(m)) == min(R, K)]
            for kind, tv in (("add", None), ("joint", value)):
                vf = tv if tv is not None else (lambda k, team, G=G: float(G[list(team), k].sum()))
                every = [value_of(m, K, vf) for m in maps]
                assert abs(assign_brute_force(G, tv).value - max(every)) <= 1e-9 * max(1.0, abs(max(every)))
                stats[f"greedy_{kind}"].append(_regret(assign_greedy(G, tv).value, every))
                stats[f"hung_{kind}"].append(_regret(assign_optimal(G, tv).value, every))
        row: dict[str, Any] = {"stage": f"assignment_R{R}_K{K}", "instances": n_instances}
        for name, vals in stats.items():
            a = np.asarray(vals)
            row[f"{name}_exact_fraction"] = float(np.mean(a <= 1e-12))
            row[f"{name}_regret_max"] = float(a.max())
            row[f"{name}_regret_mean"] = float(a.mean())
        rows.append(row)
    return rows


def _bench_map(cfg: PlannerConfig) -> tuple[Any, list[VoxelSets]]:
    from mapping import VoxelMap

    scene, cam, vmap = bunny_scene(), cfg.camera, VoxelMap()
    for az in (0.0, 2.0, 4.0):
        T = view_on_circle(az, cfg.r_off_m, cam)
        vmap.integrate(render_depth(scene, cam, T), cam.K, T)
    sets = VoxelSets.from_map(vmap)
    perturbed = perturbed_sets(sets, 40)
    return vmap, perturbed


def _timing_rows(quick: bool) -> list[dict[str, Any]]:
    cfg = PlannerConfig()
    _, perturbed = _bench_map(cfg)
    reps = 3 if quick else 20
    current = Belief(0.0, np.array([0.0, 0.0, 0.5, 0.0]), np.diag([0.01, 0.01, 0.004, 0.004]), q_c=0.01)
    predicted = current.predict(1.0)
    ring = [(2.0 * np.cos(a), 0.5 + 2.0 * np.sin(a), a + np.pi) for a in (0.0, np.pi / 2, np.pi, -np.pi / 2)]
    robots = [RobotState(f"r{i}", p, (2.0, np.pi)) for i, p in enumerate(ring)]
    single, planner = _Timings(), Planner(cfg)
    planner.plan_sets(perturbed[0], current, predicted, robots[0].pose, robots[0].limits, 1.0)  # warm
    for i in range(reps):
        single.call(lambda i=i: planner.plan_sets(perturbed[i + 1], current, predicted, robots[0].pose,  # type: ignore[misc]
                                                  robots[0].limits, 1.0, rng_seed=i))  # fmt: skip
    s50 = float(np.percentile(single.wall, 50))
    s50_cpu = float(np.percentile(single.cpu, 50))
    rows = [single.row("single_warm")]
    configs = [(R, 0, 0) for R in (1, 2, 3, 4)] + [(R, 3, k) for k in (0, 3) for R in (2, 3, 4)]
    for R, passes, restarts in configs:
        joint = JointConfig(refine_passes=passes, restarts=restarts)
        jp, t = JointPlanner(Planner(cfg), joint), _Timings()
        jp.plan(perturbed[0], current, predicted, robots[:R], 1.0)  # warm start, as for the single plans
        for i in range(reps):
            t.call(partial(jp.plan, perturbed[i + 1], current, predicted, robots[:R], 1.0, rng_seed=i))
        p50, cpu50 = float(np.percentile(t.wall, 50)), float(np.percentile(t.cpu, 50))
        extra = {"over_R_single": p50 / (R * s50), "cpu_over_R_single": cpu50 / (R * s50_cpu)}
        name = (
            f"joint_R{R}"
            + (f"_refine{passes}" if passes else "")
            + (f"_restarts{restarts}" if restarts else "")
        )
        rows.append(t.row(name, robots=R, **extra))
    return rows


def run(quick: bool = False) -> dict[str, Any]:
    """Benchmark rows (module docstring); ``quick`` runs a few iterations and instances only."""
    with single_threaded_blas():
        notes = [
            _warm_up_kernels(),
            "joint_R*: over_R_single = joint p50 / (R x single warm p50), wall and CPU",
        ]
        rows = _timing_rows(quick)
        n = 10 if quick else 200
        rows += [greedy_vs_brute(2, n, 16), greedy_vs_brute(3, n // 2, 12)]
        rows += assignment_vs_brute(5 if quick else 60)
    notes.append(
        "greedy_vs_brute: seeded random maps (3-8 frontier, 2-6 occupied ellipsoids), N=10, separation 1 m;"
        " ratio = greedy / optimum over instances with a positive optimum;"
        " rel_gap = (optimum - greedy) / |optimum| over all compared; within_5pct = rel_gap <= 0.05;"
        " regret = (optimum - greedy) / (optimum - worst admissible tuple)"
    )
    return {"name": NAME, "rows": rows, "notes": notes}
