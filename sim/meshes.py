"""Target meshes: resolve a name or path, stand the mesh upright, normalise its size, put it on the ground.

The normalised mesh is expressed in the **object frame** (``docs/frames.md``): origin at the planar centre of
its bounding box on the ground (z = 0 is the lowest vertex), x forward, z up. The same vertices are
handed to pybullet (rendering) and to open3d (tests, ground truth checks), so both see one geometry.

Names: ``bunny`` (z-up), ``duck`` and ``teddy`` (y-up in pybullet_data), ``random_urdfs/NNN`` (the
generated blobs, ~6 m across in their own units), or a path to a ``.obj`` / ``.urdf`` of your own
(``up_axis`` says how it is stored; a URDF's first visual mesh, its scale and origin are used).
"""

from __future__ import annotations

import hashlib
import logging
import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.errors import TargetError

log = logging.getLogger(__name__)

#: name -> (file under pybullet_data, up axis as stored)
BUILTIN_TARGETS: dict[str, tuple[str, str]] = {
    "bunny": ("bunny.obj", "z"),
    "duck": ("duck.obj", "y"),
    "teddy": ("teddy2_VHACD_CHs.obj", "y"),
}
_RANDOM_URDF = re.compile(r"^random_urdfs/(\d{3})$")


@dataclass(frozen=True, eq=False)
class TargetMesh:
    """A normalised triangle mesh: ``vertices`` (n, 3) m in the object frame, ``triangles`` (m, 3) int."""

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    size_m: float

    @property
    def digest(self) -> str:
        """Content hash of the normalised geometry (keys the ground-truth cache)."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(self.triangles, dtype=np.int64).tobytes())
        return h.hexdigest()[:16]

    @property
    def extent_m(self) -> np.ndarray:
        """Bounding-box size (3,)."""
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)


def _data_path() -> Path:
    import pybullet_data

    return Path(pybullet_data.getDataPath())


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import open3d as o3d

    if not path.is_file():
        raise TargetError(f"{path}: no such mesh file")
    mesh = o3d.io.read_triangle_mesh(path)
    vertices = np.asarray(mesh.vertices, dtype=float)
    triangles = np.asarray(mesh.triangles, dtype=np.int64)
    if len(vertices) < 4 or len(triangles) < 1 or not np.all(np.isfinite(vertices)):
        raise TargetError(
            f"{path}: not a readable triangle mesh ({len(vertices)} vertices, {len(triangles)} faces)"
        )
    return vertices, triangles


def _read_urdf_visual(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of the URDF's first visual mesh with its scale and origin applied, and its faces."""
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise TargetError(f"{path}: cannot parse URDF ({exc})") from None
    visual = root.find(".//visual")
    mesh_el = visual.find("geometry/mesh") if visual is not None else None
    if visual is None or mesh_el is None or not mesh_el.get("filename"):
        raise TargetError(f"{path}: URDF has no <visual><geometry><mesh filename=...>")
    vertices, triangles = _read_obj((path.parent / mesh_el.get("filename", "")).resolve())
    scale = np.array([float(s) for s in mesh_el.get("scale", "1 1 1").split()])
    origin = visual.find("origin")
    rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
    xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
    return (vertices * scale) @ _rpy_matrix(*rpy).T + np.array(xyz), triangles


def resolve_target(spec: str) -> tuple[Path, str]:
    """The mesh/URDF file and stored up axis of a target name or path."""
    if spec in BUILTIN_TARGETS:
        file, up = BUILTIN_TARGETS[spec]
        return _data_path() / file, up
    match = _RANDOM_URDF.match(spec)
    if match:
        return _data_path() / "random_urdfs" / match.group(1) / f"{match.group(1)}.urdf", "z"
    path = Path(spec).expanduser()
    if path.suffix.lower() in (".obj", ".urdf"):
        if not path.is_file():
            raise TargetError(f"{spec}: no such file")
        return path, "z"
    raise TargetError(
        f"unknown target {spec!r}: use one of {sorted(BUILTIN_TARGETS)}, random_urdfs/NNN, a .obj/.urdf"
    )


def load_target(spec: str, size_m: float = 0.9, up_axis: str | None = None) -> TargetMesh:
    """Load target ``spec``, stand it upright, scale its largest dimension to ``size_m``, put it on z = 0.

    ``up_axis`` ("y" or "z") overrides the stored up axis (needed for a user's y-up mesh).
    """
    if not (math.isfinite(size_m) and size_m > 0.0):
        raise TargetError(f"object size must be a positive length, got {size_m!r}")
    path, stored_up = resolve_target(spec)
    up = up_axis or stored_up
    if up not in ("y", "z"):
        raise TargetError(f"up_axis must be 'y' or 'z', got {up!r}")
    if path.suffix.lower() == ".urdf":
        vertices, triangles = _read_urdf_visual(path)
    else:
        vertices, triangles = _read_obj(path)
    if up == "y":
        # +90 deg about x takes the stored +y (up) onto +z.
        vertices = vertices @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]).T
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    extent = float(np.max(hi - lo))
    if extent <= 0.0:
        raise TargetError(f"{path}: degenerate mesh (zero extent)")
    scale = size_m / extent
    offset = np.array([(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, lo[2]])
    normalised = (vertices - offset) * scale
    log.debug("target %s: %d vertices, scale %.4g", spec, len(normalised), scale)
    normalised.setflags(write=False)
    triangles.setflags(write=False)
    return TargetMesh(name=spec, vertices=normalised, triangles=triangles, size_m=float(size_m))
