"""Registration: the metric refinement of a place match (ICP with small_gicp), the last stage.

It sits below :mod:`oreos.map` in the stage order although it runs last, because a map stores its
clouds through :func:`downsample` and keeps them ready for ICP. Modules:

- :mod:`~oreos.registration.config`: the method and its parameters (:class:`RegistrationConfig`);
- :mod:`~oreos.registration.points`: finite points in range, voxel downsampling, the ground;
- :mod:`~oreos.registration.icp`: prepared targets and sources, the alignment and its fitness;
- :mod:`~oreos.registration.covariances`: a cloud's covariances as a map stores them, handed back to small_gicp;
- :mod:`~oreos.registration.memory`: where a prepared target's memory comes from.
"""

from oreos.registration.config import METHODS, RegistrationConfig
from oreos.registration.covariances import stored_normals
from oreos.registration.icp import (
    PreparedSource,
    PreparedTarget,
    RegistrationResult,
    fitness,
    initial_guess,
    prepare_source,
    prepare_target,
    register,
    register_points,
    slide_ratio,
)
from oreos.registration.memory import TARGET_BYTES_PER_POINT, long_lived_allocations
from oreos.registration.points import downsample, ground_mask

__all__ = [
    "METHODS",
    "TARGET_BYTES_PER_POINT",
    "PreparedSource",
    "PreparedTarget",
    "RegistrationConfig",
    "RegistrationResult",
    "downsample",
    "fitness",
    "ground_mask",
    "initial_guess",
    "long_lived_allocations",
    "prepare_source",
    "prepare_target",
    "register",
    "register_points",
    "slide_ratio",
    "stored_normals",
]
