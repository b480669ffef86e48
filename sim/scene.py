"""The world an episode runs in and its ground truths, reusable across episodes with the same target
and camera (``sim.episode`` re-exports both names)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.ground_truth import load_ground_truth, sample_surface
from sim.meshes import TargetMesh, load_target
from sim.settings import SystemConfig
from sim.world import World


@dataclass
class Scene:
    """A world and its ground truths (rendered views for completeness, mesh surface samples for the
    shape metrics), reusable across episodes with the same target and camera."""

    target: TargetMesh
    world: World
    gt_points: np.ndarray
    gt_cache_hit: bool
    gt_surface: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def close(self) -> None:
        self.world.close()


def make_scene(cfg: SystemConfig) -> Scene:
    """Load the target, build the pybullet world, load (or render and cache) the ground truth."""
    target = load_target(cfg.sim.target, cfg.sim.object_size_m, cfg.sim.up_axis)
    world = World(target, cfg.camera)
    gt, hit = load_ground_truth(
        target,
        cfg.camera,
        n_views=cfg.sim.gt_views,
        r_off_m=cfg.sim.gt_r_off_m,
        cache_dir=cfg.sim.cache_dir or None,
    )
    surface = sample_surface(target, cfg.sim.gt_surface_spacing_m)  # one fixed seed: one ground truth
    return Scene(target=target, world=world, gt_points=gt, gt_cache_hit=hit, gt_surface=surface)
