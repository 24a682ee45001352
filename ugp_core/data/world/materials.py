"""Surface materials of the simulated world and how a LiDAR return reacts to them.

Every triangle carries a material id (uint8). The ray caster looks up three per-material
properties: reflectivity (drives intensity and the chance that a weak, far return is lost),
extra dropout (glass and wet-looking surfaces often give no return), and porosity (the chance that
a beam passes through a foliage hit and returns from something behind, as real crowns do).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np


class Material(IntEnum):
    GROUND = 0
    ASPHALT = 1
    CONCRETE = 2
    FACADE = 3
    GLASS = 4
    ROOF = 5
    METAL = 6
    CAR_PAINT = 7
    CAR_GLASS = 8
    BARK = 9
    FOLIAGE = 10
    ROCK = 11
    WOOD = 12


# Indexed by Material value. Values are rough lidar-band (905 nm) reflectances.
MATERIAL_REFLECTIVITY = np.array(
    [0.35, 0.12, 0.45, 0.40, 0.10, 0.25, 0.55, 0.50, 0.08, 0.30, 0.50, 0.40, 0.35], np.float32
)
MATERIAL_DROPOUT = np.array(
    [0.00, 0.02, 0.00, 0.01, 0.55, 0.02, 0.02, 0.03, 0.60, 0.00, 0.05, 0.00, 0.00], np.float32
)
MATERIAL_POROSITY = np.array(
    [0.00, 0.00, 0.00, 0.00, 0.00, 0.00, 0.00, 0.00, 0.00, 0.00, 0.35, 0.00, 0.00], np.float32
)

assert (
    len(MATERIAL_REFLECTIVITY) == len(MATERIAL_DROPOUT) == len(MATERIAL_POROSITY) == len(Material)
)
