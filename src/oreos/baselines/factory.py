"""Build any evaluated method by name: ``make_method("oreos" | "oreos-eq" | "locnet" |
"locnet++" | "fpfh" | "scancontext", weights=...)``."""

from __future__ import annotations

from pathlib import Path

from oreos.baselines.base import Method
from oreos.errors import ConfigError, WeightsError

METHOD_NAMES: tuple[str, ...] = ("oreos", "oreos-eq", "locnet", "locnet++", "fpfh", "scancontext")

_ARCH = {"oreos": "oreos", "oreos-eq": "oreos-eq", "locnet": "locnet", "locnet++": "locnet"}
_BASELINES = ("locnet", "locnet++")
"""Learned baselines: their shipped weights are ``src/oreos/weights/<name>.safetensors`` (trained by
``configs/<name>.yaml``, see docs/training.md); without that file they need --weights NAME=PATH."""


def parse_methods(spec: str) -> list[str]:
    """``"oreos,locnet"`` -> ``["oreos", "locnet"]``, checked against :data:`METHOD_NAMES`."""
    names = [s.strip().lower() for s in spec.split(",") if s.strip()]
    if not names:
        raise ConfigError("--methods is empty; choose from " + ", ".join(METHOD_NAMES))
    bad = [n for n in names if n not in METHOD_NAMES]
    if bad:
        raise ConfigError(f"unknown method(s) {', '.join(bad)} in --methods; choose from {', '.join(METHOD_NAMES)}")
    if len(set(names)) != len(names):
        raise ConfigError(f"--methods names a method twice: {spec}")
    return names


def parse_weights(items: list[str]) -> dict[str, Path]:
    """``["locnet=/p/a.safetensors"]`` -> ``{"locnet": Path(...)}``."""
    out: dict[str, Path] = {}
    for item in items:
        name, sep, path = item.partition("=")
        name = name.strip().lower()
        if not sep or not path or name not in _ARCH:
            raise ConfigError(
                f"--weights {item!r}: expected METHOD=PATH with METHOD one of {', '.join(_ARCH)}"
            )
        out[name] = Path(path)
    return out


def load_model(name: str, weights: dict[str, Path]):
    """The model of a learned method: the given weights file, else the shipped default."""
    from oreos.models.weights import default_weights_path, load_default, load_weights

    arch = _ARCH[name]
    if name in weights:
        return load_weights(weights[name], arch=arch)
    if name in _BASELINES:
        if not is_shipped(name):
            raise WeightsError(
                f"method {name!r} has no shipped weights here; train it (oreos train --config configs/{name}.yaml) "
                f"and pass --weights {name}=PATH.safetensors"
            )
        return load_weights(default_weights_path(name), arch=arch)
    return load_default(arch)


def is_shipped(name: str) -> bool:
    """Whether the method ``name`` has weights in the package."""
    from oreos.models.weights import default_weights_path

    return name not in _ARCH or default_weights_path(name).is_file()


def unavailable_reason(name: str, weights: dict[str, Path] | None = None, fpfh_place: str = "locnet++") -> str | None:
    """Why method ``name`` cannot run here (a missing optional extra or weights file), or None when it can."""
    weights = weights or {}
    if name in _ARCH:
        return None if name in weights or is_shipped(name) else \
            f"no shipped weights (train configs/{name}.yaml, pass --weights {name}=PATH)"
    if name == "fpfh":
        try:
            from oreos.baselines.fpfh import require_open3d

            require_open3d()
        except ConfigError:
            return "needs Open3D: pip install '.[baselines]'"
        place = fpfh_place.strip().lower()
        if place in _ARCH and unavailable_reason(place, weights) is not None:
            return f"its --fpfh-place {place} has no weights"
    return None


def available_methods(names: tuple[str, ...] = METHOD_NAMES, weights: dict[str, Path] | None = None,
                      fpfh_place: str = "locnet++") -> tuple[list[str], dict[str, str]]:
    """The methods of ``names`` that can run here, and ``{name: why not}`` of the others."""
    ok, skipped = [], {}
    for n in names:
        why = unavailable_reason(n, weights, fpfh_place)
        if why is None:
            ok.append(n)
        else:
            skipped[n] = why
    return ok, skipped


def make_method(name: str, *, weights: dict[str, Path] | None = None, fpfh_place: str = "locnet++",
                fpfh_config=None) -> Method:
    """A fresh, map-less :class:`Method` called ``name``."""
    weights = weights or {}
    if name in _ARCH:
        from oreos.baselines.deep import DeepMethod

        return DeepMethod(name, load_model(name, weights))
    if name == "scancontext":
        from oreos.baselines.scancontext import ScanContextMethod

        return ScanContextMethod()
    if name == "fpfh":
        from oreos.baselines.fpfh import FpfhRansacMethod, require_open3d

        place = fpfh_place_method(fpfh_place, weights)
        require_open3d()
        return FpfhRansacMethod(place, fpfh_config)
    raise ConfigError(f"unknown method {name!r}; choose from {', '.join(METHOD_NAMES)}")


def fpfh_place_method(fpfh_place: str, weights: dict[str, Path]) -> Method:
    """The place method that fpfh refines (``--fpfh-place``); its errors name that option."""
    place = fpfh_place.strip().lower()
    others = [n for n in METHOD_NAMES if n != "fpfh"]
    if place not in others:
        raise ConfigError(f"--fpfh-place {fpfh_place!r}: fpfh refines the places found by another method; "
                          f"choose from {', '.join(others)}")
    try:
        return make_method(place, weights=weights)
    except WeightsError as exc:
        usable = [n for n in others if n != place and (is_shipped(n) or n in weights)]
        raise WeightsError(f"--methods fpfh takes its places from --fpfh-place {place}, which cannot be loaded: {exc}; "
                           f"or choose another --fpfh-place ({', '.join(usable)})") from None
