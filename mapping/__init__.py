"""Object-centric bounded voxel map, depth fusion, frontier, completeness metric.

Pure core: never imports zenoh, pybullet, bridge or sim.
"""

from mapping.camera import Camera
from mapping.errors import InvalidInputError, MappingError

__all__ = ["Camera", "InvalidInputError", "MappingError"]
