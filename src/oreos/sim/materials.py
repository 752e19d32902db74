"""What the simulated town is made of: the materials and how a LiDAR ray sees each of them.

Every triangle of a world carries a material id (an index into
:data:`MATERIALS`, looked up by name in :data:`MAT`). Per material there is a
mean albedo and its spread (on KITTI's reflectance scale: the intensity a
return gets), the probability that a ray goes on through it (foliage, bushes,
fences, glass) and the probability that a hit gives no return at all (glass is
specular). The town builder (:mod:`oreos.sim.town`) and the ground
(:mod:`oreos.sim.ground`) pick materials from here; the LiDAR
(:mod:`oreos.sim.lidar`) reads the ray behaviour.
"""

from __future__ import annotations

import numpy as np

MATERIALS: tuple[str, ...] = (
    "road", "sidewalk", "terrain", "building", "wall", "fence", "trunk", "foliage", "bush",
    "pole", "sign", "car", "kerb", "construction", "pedestrian", "roof", "glass",
)
MAT = {name: i for i, name in enumerate(MATERIALS)}
# mean albedo (KITTI-like reflectance scale) and spread per material
ALBEDO_MEAN = np.array([0.22, 0.30, 0.36, 0.30, 0.28, 0.25, 0.30, 0.42, 0.40,
                        0.30, 0.85, 0.18, 0.30, 0.60, 0.25, 0.22, 0.10], np.float32)
ALBEDO_SPREAD = np.array([0.04, 0.06, 0.08, 0.12, 0.08, 0.08, 0.06, 0.08, 0.08,
                          0.10, 0.10, 0.15, 0.05, 0.25, 0.10, 0.08, 0.05], np.float32)
# probability that a ray hitting the material goes on through it (foliage, fences)
PASS_THROUGH = np.zeros(len(MATERIALS), np.float32)
PASS_THROUGH[MAT["foliage"]] = 0.40
PASS_THROUGH[MAT["bush"]] = 0.15
PASS_THROUGH[MAT["fence"]] = 0.55
PASS_THROUGH[MAT["glass"]] = 0.30
# probability that a ray hitting the material gives no return at all (glass: specular)
LOSS = np.zeros(len(MATERIALS), np.float32)
LOSS[MAT["glass"]] = 0.60
