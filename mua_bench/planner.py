"""Planner benchmark on a realistic map: the pybullet_data bunny (scaled to 0.9 m) seen from 3 views,
rendered with open3d ray casting and fused into the default 3 cm ``VoxelMap``.

Stages timed (ms): the map proxy (clustering both voxel sets + MVEE fitting) cold and warm, MVEE
fitting alone, scoring of all 72 candidates x N=40 samples with exact clipping, the cold first plan
(fresh planner), warm whole plans; plus, measured in the same run, the cold clustering search next to
scikit-learn's ``GaussianMixture`` swept over the same k range on the same points, and the speed ratio
and area agreement of the fast scorer against the rasterizing reference. ``run`` returns rows; the
``mua-nbv bench`` CLI prints and stores them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from estimator.belief import Belief
from mapping.camera import Camera
from mapping.geometry import planar_T_batch
from mua_bench.scenes import BUNNY_SIZE_M, bunny_scene, perturbed_sets, render_depth, view_on_circle
from mua_config.extras import install_hint
from planner import kernels
from planner.clustering import select_gmm
from planner.config import PlannerConfig
from planner.ellipsoids import Ellipsoids, cluster_ellipsoids
from planner.planner import Planner
from planner.projection import project
from planner.proxy import EllipsoidProxy, ProxyResult, VoxelSets
from planner.raster import raster_areas
from planner.score import _stack, expected_scores, relative_poses
from planner.threads import single_threaded_blas

NAME = "planner"


@dataclass
class _Timings:
    """Wall-clock and CPU (process) times of repeated calls, in ms. CPU time is reported too because the
    2-core machine is shared: under load the wall clock also counts time spent waiting for a core."""

    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)

    def call(self, fn: Callable[[], Any]) -> Any:
        w, c = time.perf_counter(), time.process_time()
        out = fn()
        self.wall.append(1e3 * (time.perf_counter() - w))
        self.cpu.append(1e3 * (time.process_time() - c))
        return out

    def row(self, stage: str, **extra: Any) -> dict[str, Any]:
        a = np.asarray(self.wall)
        row = {
            "stage": stage,
            "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)),
            "n": int(a.size),
            "p90_ms": float(np.percentile(a, 90)),
            "cpu_p50_ms": float(np.percentile(self.cpu, 50)),
        }
        row.update(extra)
        return row


def _split_ms(fits: list[ProxyResult]) -> dict[str, float]:
    """Median clustering and ellipsoid-fitting parts (wall ms) of proxy fits."""
    return {
        "clustering_p50_ms": float(np.median([f.clustering_ms for f in fits])),
        "ellipsoids_p50_ms": float(np.median([f.ellipsoids_ms for f in fits])),
    }


def _time(fn: Callable[[], Any], n: int) -> _Timings:
    t = _Timings()
    for _ in range(n):
        t.call(fn)
    return t


def _warm_up_kernels() -> str:
    """Load (or, on the first run ever, compile) the numba kernels before anything is timed."""
    t0 = time.perf_counter()
    compiled = kernels.get() is not None
    if compiled:
        cluster_ellipsoids(np.random.default_rng(0).normal(size=(40, 3)), np.zeros(40, dtype=int), 0.03)
        project(
            np.eye(4)[None],
            Ellipsoids.from_dual(np.array([[0.0, 0.0, 2.0]]), np.eye(3)[None] * 0.01),
            Camera(),
        )
    took = 1e3 * (time.perf_counter() - t0)
    return f"kernels: {'numba' if compiled else 'numpy (numba not available)'}, first call {took:.0f} ms"


def _clustering_vs_sklearn(
    proxy: EllipsoidProxy, sets: VoxelSets, cfg: PlannerConfig, quick: bool, notes: list[str]
) -> list[dict[str, Any]]:
    """Our cold BIC search next to scikit-learn's ``GaussianMixture`` swept over the same k range on
    the same points (the sub-sample the proxy clusters), with the same covariance floor and tolerance."""
    try:
        from sklearn.mixture import GaussianMixture
    except ImportError as exc:
        notes.append(f"scikit-learn comparison skipped: {exc} ({install_hint('bench')})")
        return []
    reg = sets.resolution_m**2 / 12.0
    k_hi = 4 if quick else cfg.k_max_frontier
    rows = []
    for kind, X in (("frontier", sets.frontier), ("occupied", sets.occupied)):
        Xs = proxy._subsample(X)
        ours = _Timings()
        mix = ours.call(lambda Xs=Xs: select_gmm(Xs, 1, k_hi, reg, seed=cfg.seed, tol=cfg.em_tol))  # type: ignore[misc]
        theirs = _Timings()

        def sweep(Xs: np.ndarray = Xs) -> tuple[int, float]:
            bics = {
                k: GaussianMixture(k, reg_covar=reg, tol=cfg.em_tol, max_iter=cfg.em_max_iter, random_state=0)
                .fit(Xs)
                .bic(Xs)
                for k in range(1, min(k_hi, Xs.shape[0]) + 1)
            }
            best = min(bics, key=bics.__getitem__)
            return best, bics[best]

        k_sk, bic_sk = theirs.call(sweep)
        rows.append(
            ours.row(
                f"clustering_{kind}_vs_sklearn",
                points=int(Xs.shape[0]),
                k_range=f"1-{k_hi}",
                k_ours=mix.k,
                bic_ours=mix.bic,
                sklearn_ms=theirs.wall[0],
                k_sklearn=k_sk,
                bic_sklearn=bic_sk,
                sklearn_over_ours=theirs.wall[0] / ours.wall[0],
            )
        )
    notes.append(
        "clustering_*_vs_sklearn: our cold BIC search (coarse-to-fine k, merge/split refinement) vs a full"
        " GaussianMixture sweep (k-means init, same reg_covar and tol), one run each, same points"
    )
    return rows


def run(quick: bool = False) -> dict[str, Any]:
    """Benchmark rows (see the module docstring); ``quick`` runs a few iterations only."""
    with single_threaded_blas():  # as inside Planner.plan, so the stage timings add up
        return _run(quick)


def _run(quick: bool) -> dict[str, Any]:
    from mapping import VoxelMap

    reps = 3 if quick else 30
    cfg = PlannerConfig()
    cam = cfg.camera
    scene = bunny_scene()
    vmap = VoxelMap()
    for az in (0.0, 2.0, 4.0):  # three views at the stand-off distance
        T = view_on_circle(az, cfg.r_off_m, cam)
        vmap.integrate(render_depth(scene, cam, T), cam.K, T)
    sets = VoxelSets.from_map(vmap)
    notes = [
        f"map: bunny {BUNNY_SIZE_M} m, 3 views, {sets.frontier.shape[0]} frontier and"
        f" {sets.occupied.shape[0]} occupied voxels at {sets.resolution_m * 100:.0f} cm",
        "targets: scoring <= 15 ms, plan_warm p50 <= 20 ms and p90 <= 30 ms, plan_cold <= 150 ms",
        _warm_up_kernels(),
        "plan_warm: map changed by 1% between plans (re-clustered, warm-started); plan_warm_same_map:"
        " unchanged map (cached ellipsoids, e.g. a retried query); plan_warm_after_new_view: a new"
        " depth view fused before each plan",
    ]

    # clustering: cold (no warm start) and warm (from the previous result on the same map)
    cold, cold_fits = _Timings(), []
    for _ in range(max(2, reps // 3)):  # a fresh proxy each time: no warm start, no cached result
        cold_fits.append(cold.call(lambda: EllipsoidProxy.from_config(cfg).fit(sets)))
    proxy = EllipsoidProxy.from_config(cfg)
    fitted = proxy.fit(sets)
    # warm re-fits on slightly changed maps (1% of each set dropped, a different 1% each time): an
    # unchanged map would only return the cached result
    perturbed = perturbed_sets(sets, reps)
    warm_clust, warm_fits = _Timings(), []
    for p in perturbed:
        warm_fits.append(warm_clust.call(lambda p=p: proxy.fit(p)))  # type: ignore[misc]
    fitted = proxy.fit(sets)
    notes.append(f"mixtures: k_frontier={fitted.k_frontier}, k_occupied={fitted.k_occupied}")
    n_ell = fitted.frontier.count + fitted.occupied.count
    lf, lo = fitted.labels_frontier, fitted.labels_occupied

    def fit_mvee() -> None:  # MVEE fitting alone, on the cluster labels of the last fit
        if lf is not None:
            cluster_ellipsoids(sets.frontier, lf, sets.resolution_m, cfg.mvee_tol)
        if lo is not None:
            cluster_ellipsoids(sets.occupied, lo, sets.resolution_m, cfg.mvee_tol)

    mvee = _time(fit_mvee, reps)

    # scoring all 72 candidates x 40 samples with exact clipping
    current = Belief(0.0, np.array([0.0, 0.0, 0.5, 0.0]), np.diag([0.01, 0.01, 0.004, 0.004]), q_c=0.01)
    predicted = current.predict(1.0)
    planner = Planner(cfg)
    wide = ((5.0, 0.0, np.pi), (100.0, 100.0), 1.0)  # limits that make every candidate reachable
    plan0 = planner.plan(vmap, current, predicted, *wide, rng_seed=0)
    T_wc = np.stack([c.T_world_cam for c in plan0.candidates])
    states = predicted.sample(np.random.default_rng(0), cfg.n_samples)
    T_wo = planar_T_batch(states[:, :2], predicted.sample_headings(states))
    scoring = _time(
        lambda: expected_scores(T_wc, T_wo, fitted.frontier, fitted.occupied, cam, cfg.alpha).mean(axis=1),
        reps,
    )
    ell, _ = _stack(fitted.frontier, fitted.occupied)
    clipped = float(project(relative_poses(T_wc, T_wo).reshape(-1, 4, 4), ell, cam).clipped.mean())
    rows = [
        cold.row("proxy_cold", **_split_ms(cold_fits)),
        warm_clust.row("proxy_warm", **_split_ms(warm_fits)),
        mvee.row("ellipsoids", n_ellipsoids=n_ell),
        scoring.row("scoring", pairs=int(T_wc.shape[0] * cfg.n_samples * n_ell), clipped_fraction=clipped),
    ]

    # whole plans: the cold first plan of a fresh planner; warm plans on the same map; warm plans
    # right after new views were fused (the episode case)
    colds = _Timings()
    for _ in range(1 if quick else 3):
        colds.call(lambda: Planner(cfg).plan(vmap, current, predicted, *wide, rng_seed=1))
    warm = _Timings()
    for i, p in enumerate(perturbed):
        warm.call(lambda i=i, p=p: planner.plan_sets(p, current, predicted, *wide, rng_seed=i))  # type: ignore[misc]
    same = _Timings()
    for i in range(reps):
        same.call(lambda i=i: planner.plan_sets(perturbed[-1], current, predicted, *wide, rng_seed=i))  # type: ignore[misc]
    changed = _Timings()
    for az in (1.0, 3.0, 5.0)[: 1 if quick else 3]:
        T = view_on_circle(az, cfg.r_off_m, cam)
        vmap.integrate(render_depth(scene, cam, T), cam.K, T)
        changed.call(lambda: planner.plan(vmap, current, predicted, *wide, rng_seed=7))
    rows += [
        colds.row("plan_cold"),
        warm.row("plan_warm"),
        same.row("plan_warm_same_map"),
        changed.row("plan_warm_after_new_view"),
    ]

    rows += _clustering_vs_sklearn(proxy, sets, cfg, quick, notes)

    # fast scorer vs the rasterizing reference on the same views
    n_views = 4 if quick else 16
    T_co = relative_poses(T_wc[:: max(1, T_wc.shape[0] // n_views)], T_wo[:1]).reshape(-1, 4, 4)
    fast = _time(lambda: project(T_co, ell, cam), 5)
    raster = _time(lambda: raster_areas(T_co, ell, cam), 1)
    areas, ref = project(T_co, ell, cam).area, raster_areas(T_co, ell, cam)
    rel = float(abs(areas.sum() - ref.sum()) / max(ref.sum(), 1.0))
    ratio = float(np.median(raster.wall) / np.median(fast.wall))
    rows.append(
        fast.row(
            "fast_projection",
            views=int(T_co.shape[0]),
            raster_ms=float(raster.wall[0]),
            raster_over_fast=ratio,
            area_rel_diff=rel,
        )
    )
    notes.append(
        f"fast vs raster on {T_co.shape[0]} views x {ell.count} ellipsoids: total area differs by {rel:.2e}"
        f" (relative), the raster reference is {ratio:.0f}x slower"
    )
    return {"name": NAME, "rows": rows, "notes": notes}
