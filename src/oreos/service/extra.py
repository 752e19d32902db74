"""Whether the optional extra ``service`` is installed, said in one line when it is not."""

from __future__ import annotations

_EXTRA = {"fastapi": "fastapi", "uvicorn": "uvicorn", "multipart": "python-multipart", "httpx": "httpx"}


def require_extra(*modules: str) -> None:
    """:class:`~oreos.errors.ConfigError` naming the install command if a package of the ``service`` extra is
    missing (default: all of them)."""
    import importlib.util

    from oreos.errors import ConfigError

    missing = [_EXTRA[m] for m in (modules or tuple(_EXTRA)) if importlib.util.find_spec(m) is None]
    if missing:
        raise ConfigError(f"oreos serve needs {', '.join(missing)}: pip install 'oreos[service]'")
