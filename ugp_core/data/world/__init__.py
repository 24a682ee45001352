"""Procedural outdoor worlds (roads, terrain, buildings, vegetation, vehicles, clutter) as
triangle meshes for the LiDAR simulator.

Entry point: `generate_world(style, seed, drive_length)`.
"""

from ugp_core.data.world.generate import World, generate_world, resolve_style
from ugp_core.data.world.materials import Material
from ugp_core.data.world.mesh import TriangleMesh
from ugp_core.data.world.styles import STYLES, WorldStyle

__all__ = [
    "World",
    "generate_world",
    "resolve_style",
    "Material",
    "TriangleMesh",
    "STYLES",
    "WorldStyle",
]
