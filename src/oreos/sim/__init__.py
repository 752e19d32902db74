"""The simulator: worlds that are made, not read, driven by a simulated LiDAR and written as datasets.

A procedural town is laid along a trajectory, deterministic from a seed, and
scanned session after session; the scans are written in the KITTI odometry
layout, so every stage after this one reads them as it reads a real dataset.
The modules, roughly in the order a simulation uses them:

- :mod:`~oreos.sim.trajectory`: the drives (KITTI 00's and MulRan's poses, procedural loops).
- :mod:`~oreos.sim.world`: :class:`~oreos.sim.world.World`, the town around a route, and its
  :class:`~oreos.sim.world.WorldConfig`; it is made of:

  - :mod:`~oreos.sim.materials`: materials, their albedo and how rays pass through or are lost;
  - :mod:`~oreos.sim.parts`: geometry as instances of unit templates, and their triangles;
  - :mod:`~oreos.sim.districts`: the kinds of neighbourhood and where each lies;
  - :mod:`~oreos.sim.streets`: the house types a district repeats (the repetition effect);
  - :mod:`~oreos.sim.ground`: the road's heights, the terrain, and the ground's triangles per tile;
  - :mod:`~oreos.sim.town`: the town builder, which walks the road and places, through
    :mod:`~oreos.sim.placement` (no overlaps), the :mod:`~oreos.sim.roadside` (kerbs, parking,
    poles, street trees, furniture) and the :mod:`~oreos.sim.lots` (fronts, buildings, gardens,
    the blocks behind), with :mod:`~oreos.sim.gardens` closing the gaps between houses (the gardens effect);
  - :mod:`~oreos.sim.session_changes`: what differs between sessions (parked cars, vegetation,
    construction).

- :mod:`~oreos.sim.beams`: the simulated LiDAR (beams, mounting, noise knobs) and its rays.
- :mod:`~oreos.sim.scenes`: Embree scenes of the tiles near the sensor, and the raw ray cast.
- :mod:`~oreos.sim.lidar`: one scan: casting, pass-through, windows, agents, dropout, noise, intensity.
- :mod:`~oreos.sim.sessions`: sessions of one world rendered and written in the KITTI layout
  (:func:`~oreos.sim.sessions.simulate`, behind ``oreos simulate``).
- :mod:`~oreos.sim.realism`: the realism effects, each of which can be switched off.
- :mod:`~oreos.sim.version`: the simulator's digest (a hash of this package's sources and the sensor presets).
"""
