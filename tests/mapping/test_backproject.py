"""Back-projection follows the Camera pixel convention; round trips through the pinhole model."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from mapping_render import look_at, render_depth, sphere_mesh

from mapping import Camera, backproject, depth_to_points
from mapping.geometry import invert_T, transform_points

intrinsics = st.tuples(
    st.floats(50.0, 1000.0), st.floats(50.0, 1000.0), st.floats(-20.0, 40.0), st.floats(-20.0, 40.0)
)


@settings(max_examples=60, deadline=None)
@given(k=intrinsics, seed=st.integers(0, 2**32 - 1))
def test_backprojected_points_project_onto_their_own_pixels(
    k: tuple[float, float, float, float], seed: int
) -> None:
    fx, fy, cx, cy = k
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.1, 5.0, size=(6, 9))
    depth[rng.random(depth.shape) < 0.3] = rng.choice([0.0, np.nan, np.inf])
    pts = backproject(depth, K)
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0))
    assert pts.shape == (len(u), 3)
    np.testing.assert_allclose(pts[:, 2], depth[v, u])
    proj = pts @ K.T
    np.testing.assert_allclose(proj[:, 0] / proj[:, 2], u, atol=1e-9)
    np.testing.assert_allclose(proj[:, 1] / proj[:, 2], v, atol=1e-9)


def test_max_range_drops_far_returns() -> None:
    K = Camera().K
    depth = np.array([[1.0, 2.0], [3.0, 0.5]])
    assert len(backproject(depth, K, max_range_m=1.5)) == 2
    assert len(backproject(depth, K)) == 4


def test_rendered_sphere_backprojects_onto_its_surface() -> None:
    """The oracle and the helper agree on the pixel convention: points lie on the sphere to < 1 mm."""
    center, radius = np.array([0.1, -0.05, 0.4]), 0.3
    T = look_at(np.array([1.7, 0.3, 0.3]), center)
    depth = render_depth([sphere_mesh(radius, tuple(center))], T)
    pts = depth_to_points(depth, Camera().K, T)
    assert len(pts) > 5000
    # open3d's sphere is a polyhedron inscribed in the sphere: points lie at most its sagitta inside.
    r = np.linalg.norm(pts - center, axis=1)
    assert np.all(r <= radius + 1e-4) and np.all(r > radius - 1e-3)
    # depth_to_points is backproject followed by the rigid transform.
    back = transform_points(invert_T(T), pts)
    np.testing.assert_allclose(back, backproject(depth, Camera().K), atol=1e-9)


def test_open3d_pinhole_rays_agree_after_the_half_pixel_shift() -> None:
    """``create_rays_pinhole`` shoots through (u + 0.5, v + 0.5): with cx + 0.5, cy + 0.5 it renders the
    same z-depth as the Camera convention (t_hit times the ray's optical-axis component)."""
    import open3d as o3d

    cam = Camera()
    center = np.array([0.0, 0.0, 0.4])
    mesh = sphere_mesh(0.3, tuple(center))
    T = look_at(np.array([1.5, -0.4, 0.3]), center)
    K_shift = cam.K.copy()
    K_shift[0, 2] += 0.5
    K_shift[1, 2] += 0.5
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    rays = scene.create_rays_pinhole(
        o3d.core.Tensor.from_numpy(K_shift), o3d.core.Tensor.from_numpy(invert_T(T)), cam.width, cam.height
    ).numpy()
    t_hit = scene.cast_rays(o3d.core.Tensor.from_numpy(rays))["t_hit"].numpy()
    z_depth = t_hit * (rays[..., 3:] @ T[:3, 2])
    ours = render_depth([mesh], T)
    hit = np.isfinite(ours)
    assert np.array_equal(hit, np.isfinite(z_depth)) and np.count_nonzero(hit) > 5000
    np.testing.assert_allclose(z_depth[hit], ours[hit], atol=1e-4)
