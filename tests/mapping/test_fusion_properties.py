"""Random boxes seen from random poses: fusion never carves inside the object, hits hug its surface."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from mapping_render import box_mesh, look_at, render_depth

from mapping import Camera, Label, VoxelMap

CAM = Camera()
HALF_DIAGONAL = 0.03 * np.sqrt(3.0) / 2.0


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_random_box_and_views(seed: int) -> None:
    rng = np.random.default_rng(seed)
    size = rng.uniform(0.1, 0.6, 3)
    center = np.r_[rng.uniform(-0.2, 0.2, 2), size[2] / 2 + 0.02 + rng.uniform(0.0, 0.2)]
    mesh = box_mesh(tuple(size), tuple(center))
    m = VoxelMap()
    for _ in range(3):
        a, r, h = rng.uniform(0.0, 2.0 * np.pi), rng.uniform(0.8, 2.2), rng.uniform(0.05, 1.2)
        T = look_at(np.r_[r * np.cos(a), r * np.sin(a), h], center + rng.uniform(-0.15, 0.15, 3))
        m.integrate(render_depth([mesh], T), CAM.K, T)
    for label in (Label.FREE, Label.OCCUPIED):
        c = m.centers(label)
        q = np.abs(c - center) - size / 2.0
        sd = np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
        if label == Label.FREE:
            assert np.all(sd > 0.0)
        else:
            assert np.all(np.abs(sd) <= HALF_DIAGONAL)
