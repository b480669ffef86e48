"""The compiled (numba) kernels against the numpy code they replace, and the numpy fallback."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator

import numpy as np
import pytest
from planner_helpers import CAM, moving_beliefs, random_ellipsoids, random_view, shell_sets

from planner import kernels
from planner.config import PlannerConfig
from planner.ellipsoids import mvee_batch, thicken
from planner.planner import Planner
from planner.projection import project

pytestmark = pytest.mark.skipif(not kernels.enabled(), reason="numba not installed")


@pytest.fixture
def numpy_only() -> Iterator[None]:
    """Run the body with the numpy code paths (the compiled kernels hidden)."""
    saved = kernels._KERNELS
    kernels._KERNELS = None
    try:
        yield
    finally:
        kernels._KERNELS = saved


def _with_numpy(fn, *args):  # type: ignore[no-untyped-def]
    saved = kernels._KERNELS
    kernels._KERNELS = None
    try:
        return fn(*args)
    finally:
        kernels._KERNELS = saved


def _views(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = [random_view(rng, (0.3, 2.2)) for _ in range(n)]  # close views: clipped and straddling pairs
    return np.stack(T)


@pytest.mark.parametrize("exact", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_compiled_projection_equals_numpy(seed: int, exact: bool) -> None:
    ell = random_ellipsoids(np.random.default_rng(100 + seed), 25)
    T = _views(seed, 120)
    fast, ref = project(T, ell, CAM, exact), _with_numpy(project, T, ell, CAM, exact)
    for flag in ("behind", "clipped", "straddling"):
        np.testing.assert_array_equal(getattr(fast, flag), getattr(ref, flag))
    assert ref.clipped.any() and (ref.behind.any() or ref.straddling.any())
    np.testing.assert_allclose(fast.depth_m, ref.depth_m, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.area, ref.area, rtol=1e-9, atol=1e-9)


def test_compiled_4x4_inverse() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        a = rng.normal(size=(4, 4))
        m = a @ a.T + 0.1 * np.eye(4)
        out = np.empty(16)
        kernels.get()["inv4"](m.ravel().copy(), out)  # type: ignore[index]
        np.testing.assert_allclose(out.reshape(4, 4), np.linalg.inv(m), rtol=1e-9, atol=1e-9)


def _cluster_sets(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    sets = []
    for _ in range(12):
        n = int(rng.integers(8, 200))
        pts = np.round(rng.normal(0.0, rng.uniform(0.02, 0.2, 3), (n, 3)) / 0.03) * 0.03
        if rng.random() < 0.3:
            pts[:, 2] = 0.0  # a flat cluster: thickened as in cluster_ellipsoids
        sets.append(thicken(np.unique(pts, axis=0), 0.03))
    return sets


@pytest.mark.parametrize("seed", range(5))
def test_compiled_mvee_contains_every_point_and_matches_numpy_volume(seed: int) -> None:
    """Both stop by the same rule (volume within (1 + tol)^(3/2) of the optimum), so they agree
    within that factor even where rounding makes their iterations part ways."""
    sets, tol = _cluster_sets(seed), 1e-2
    c_fast, A_fast = mvee_batch(sets, tol)
    _, A_ref = _with_numpy(mvee_batch, sets, tol)
    for s, c, A in zip(sets, c_fast, A_fast, strict=True):
        d = s - c
        assert np.einsum("pi,ij,pj->p", d, A, d).max() <= 1.0 + 1e-9
    ratio = np.sqrt(np.linalg.det(A_ref) / np.linalg.det(A_fast))  # volume fast / volume ref
    assert np.all(np.abs(np.log(ratio)) <= 1.5 * np.log1p(tol) + 1e-9)
    close = np.all(np.isclose(A_fast, A_ref, rtol=1e-6, atol=0.0), axis=(1, 2))
    assert close.mean() >= 0.75  # most clusters follow the numpy iterations to rounding


def test_plans_with_and_without_the_kernels_choose_the_same_view() -> None:
    sets = shell_sets()
    current, predicted = moving_beliefs()
    args = (sets, current, predicted, (2.0, 0.0, np.pi), (100.0, 100.0), 1.0)
    fast = [Planner(PlannerConfig()).plan_sets(*args, rng_seed=s) for s in range(3)]
    ref = [_with_numpy(lambda s=s: Planner(PlannerConfig()).plan_sets(*args, rng_seed=s)) for s in range(3)]
    for f, r in zip(fast, ref, strict=True):
        assert f.best_index == r.best_index
        scores_f = np.array([c.score for c in f.candidates])
        scores_r = np.array([c.score for c in r.candidates])
        # the MVEE stopping rule bounds each ellipsoid's volume within 1 % (see the test above)
        scale = np.nanmax(np.abs(scores_r))
        np.testing.assert_allclose(scores_f, scores_r, rtol=0, atol=1e-2 * scale)


def test_the_environment_switch_selects_the_numpy_code() -> None:
    code = (
        "from planner import kernels, projection; from planner_helpers import CAM, random_ellipsoids;"
        "import numpy as np; e = random_ellipsoids(np.random.default_rng(0), 3);"
        "p = projection.project(np.eye(4)[None] + 0.0, e, CAM); print(kernels.enabled(), p.area.shape)"
    )
    env = {**os.environ, "MUA_NBV_NUMBA": "0"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120,
        cwd=os.path.dirname(__file__), check=True,
    )  # fmt: skip
    assert out.stdout.split() == ["False", "(1,", "3)"]


def test_compiled_rank_weights_equal_numpy_with_ties_and_behind() -> None:
    from planner.score import depth_rank_weights

    rng = np.random.default_rng(5)
    depth = np.round(rng.uniform(0.0, 3.0, (400, 30)), 1)  # many equal depths
    behind = rng.random((400, 30)) < 0.2
    fast = depth_rank_weights(depth, behind, 0.5)
    ref = _with_numpy(depth_rank_weights, depth, behind, 0.5)
    np.testing.assert_array_equal(fast, ref)
