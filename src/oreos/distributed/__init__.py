"""Map building on a cluster: ``oreos build-map --engine ray`` (:mod:`oreos.distributed.ray_build`).

Needs the optional extra ``distributed`` (``pip install 'oreos[distributed]'``:
``ray[data]``); :func:`require_ray` says so in one line when it is missing.
"""

from __future__ import annotations

from oreos.errors import ConfigError

INSTALL_HINT = "pip install 'oreos[distributed]'"


def require_ray() -> None:
    """:class:`~oreos.errors.ConfigError` naming the extra when Ray (with Ray Data) cannot be imported."""
    import importlib.util

    if importlib.util.find_spec("ray") is None or importlib.util.find_spec("ray.data") is None:
        raise ConfigError(f"--engine ray needs Ray Data (ray[data]), which is not installed: {INSTALL_HINT}")
