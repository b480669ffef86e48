"""Along-track measurement noise end to end: the episode reports each fix's 2x2 covariance to the
estimator (only when sigma_along_m > 0), the belief becomes anisotropic, and ring and ellipse differ."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from estimator import Belief
from sim.episode import make_scene, run_episode
from sim.local import LocalEstimator, local_ports
from sim.settings import SystemConfig, system_config_from_mapping


class RecordingEstimator:
    """The real in-process estimator port, noting what each ``update`` was given."""

    def __init__(self, inner: LocalEstimator) -> None:
        self.inner = inner
        self.covs: list[np.ndarray | None] = []

    def start_episode(self, episode_id: str) -> None:
        self.inner.start_episode(episode_id)

    def update(
        self, t_s: float, xy: np.ndarray, sigma_m: float | None = None, cov: np.ndarray | None = None
    ) -> Belief:
        self.covs.append(None if cov is None else np.array(cov))
        return self.inner.update(t_s, xy, sigma_m, cov)

    def belief_at(self, t_s: float) -> Belief:
        return self.inner.belief_at(t_s)


def _cfg(cache: Path, sigma_along_m: float, shape: str) -> SystemConfig:
    return system_config_from_mapping({
        "sim": {"cache_dir": str(cache / "cache")},
        "episode": {"iterations": 2},
        "trajectory": {"kind": "circle"},
        "measurement": {"sigma_along_m": sigma_along_m},
        # the paper's candidate rule: capped at the camera's range, both shapes reach the same cap here
        "planner": {"policy": "tracking", "candidate_shape": shape, "range_rule": "paper"},
    })


def _run(cfg: SystemConfig, scene: Any) -> tuple[Any, RecordingEstimator]:
    est, plan = local_ports(cfg.estimator, cfg.map, cfg.planner)
    rec = RecordingEstimator(est)
    return run_episode(cfg, rec, plan, seed=2, scene=scene), rec


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[float, str], Any]:
    cache = tmp_path_factory.mktemp("gt")
    scene = make_scene(_cfg(cache, 0.0, "ellipse"))
    try:
        return {(s, g): _run(_cfg(cache, s, g), scene) for s in (0.0, 0.3) for g in ("ring", "ellipse")}
    finally:
        scene.close()


def _pos_cov_ratio(result: Any) -> list[float]:
    """max / min eigenvalue of the position block of the recorded belief, per iteration."""
    out = []
    for it in result.iterations:
        w = np.linalg.eigvalsh(np.array(it["belief_cov"])[:2, :2])
        out.append(float(w[1] / w[0]))
    return out


def test_covariance_is_reported_only_when_anisotropic(runs: dict[tuple[float, str], Any]) -> None:
    _, iso = runs[(0.0, "ellipse")]
    _, aniso = runs[(0.3, "ellipse")]
    assert iso.covs and all(c is None for c in iso.covs)
    assert len(aniso.covs) == len(iso.covs)
    for c in aniso.covs:
        assert c is not None
        w = np.linalg.eigvalsh(c)
        np.testing.assert_allclose(w, [0.1**2, 0.1**2 + 0.3**2], rtol=1e-12)


def test_anisotropic_noise_elongates_the_belief_and_separates_ring_from_ellipse(
    runs: dict[tuple[float, str], Any],
) -> None:
    iso_ring, iso_ell = runs[(0.0, "ring")][0], runs[(0.0, "ellipse")][0]
    ring, ell = runs[(0.3, "ring")][0], runs[(0.3, "ellipse")][0]
    # isotropic: position covariance c*I, so the ellipse is the ring (to rounding: ~1e-15 m)
    assert max(_pos_cov_ratio(iso_ell)) == pytest.approx(1.0, abs=1e-9)
    assert _pose_gap(iso_ring, iso_ell) < 1e-9
    # along-track noise: clearly elongated, and the candidate geometries pick different viewpoints
    assert min(_pos_cov_ratio(ell)) > 1.5
    assert _pose_gap(ring, ell) > 0.01


def _pose_gap(a: Any, b: Any) -> float:
    """Largest distance (m) between the viewpoints two runs chose at the same iteration."""
    return max(
        float(np.hypot(*(np.array(x["chosen_pose"][:2]) - np.array(y["chosen_pose"][:2]))))
        for x, y in zip(a.iterations[1:], b.iterations[1:], strict=True)
    )
