"""``oreos serve``: localization as an HTTP service (FastAPI on uvicorn), and its Python client.

The model and the map are loaded once; ``POST /localize`` takes the bytes of
a scan file (``X-Filename`` picks the reader) or a multipart upload and
answers the JSON line of ``oreos localize --json``. A fixed pool of worker
threads runs the localizer, at most ``workers + queue`` requests are admitted
at once (then ``503`` with ``Retry-After``), each has a deadline (``504``).

Modules, one concept each: :mod:`~oreos.service.config` (options),
:mod:`~oreos.service.errors` (HTTP errors, shared with the client),
:mod:`~oreos.service.payload` (request bytes -> points, the JSON answer),
:mod:`~oreos.service.pool` (bounded worker pool),
:mod:`~oreos.service.engine` (the loaded localizer and its state),
:mod:`~oreos.service.app` (the HTTP routes), :mod:`~oreos.service.connections`
(header deadline, connection cap), :mod:`~oreos.service.server` (uvicorn,
signals) and :mod:`~oreos.service.client` (:class:`OreosClient`).

This package needs the optional extra ``service`` (``pip install 'oreos[service]'``);
only :mod:`~oreos.service.config`, :mod:`~oreos.service.errors`,
:mod:`~oreos.service.payload` and :mod:`~oreos.service.pool` import without it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from oreos.service.config import ServiceConfig
from oreos.service.errors import ServiceError
from oreos.service.extra import require_extra

if TYPE_CHECKING:
    from oreos.service.client import OreosClient

__all__ = ["OreosClient", "ServiceConfig", "ServiceError", "require_extra"]

def __getattr__(name: str) -> Any:
    if name == "OreosClient":  # httpx only when the client is used
        from oreos.service.client import OreosClient

        return OreosClient
    raise AttributeError(name)
