"""Which model to localize with: weights from a file, the shipped defaults, or the ones a map names; and in
which runtime.

:func:`load_model` gives a torch model (to build maps, train, evaluate). :func:`load_inference_model` and
:func:`load_map_model` (what :meth:`oreos.localization.localizer.Localizer.load` uses) give the torch-free
ONNX runtime (:mod:`oreos.models.onnx_runtime`) where the weights have a checked ONNX export (the shipped
``oreos-eq`` and ``oreos``), else the torch model (a debug log line says why; a warning where an export
exists but is refused); torch is imported only then. ``runtime`` (or the environment variable
``OREOS_RUNTIME``): ``auto`` (that choice), ``onnx`` (the ONNX runtime or a
:class:`~oreos.errors.WeightsError`), ``torch`` (torch always). Either runtime runs the network at
:func:`~oreos.models.onnx_runtime.inference_threads` threads (1 unless set; :func:`torch_threads`).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from oreos.errors import ConfigError, MapError

if TYPE_CHECKING:
    from oreos.models.base import DescriptorModel

log = logging.getLogger(__name__)

RUNTIMES: tuple[str, ...] = ("auto", "onnx", "torch")
DEFAULT_ARCHS: tuple[str, ...] = ("oreos-eq", "oreos")
"""The shipped architectures tried, in this order, where none is asked for."""
RUNTIME_ENV = "OREOS_RUNTIME"
"""The environment variable that picks the runtime where no ``runtime`` is passed (default ``auto``)."""


def map_weights(manifest: dict[str, Any], map_dir: str | Path) -> tuple[str | Path | None, str | None]:
    """``(weights file, None)`` or ``(None, shipped architecture)`` of the model a map was built with."""
    ident = manifest["model"]
    source = str(ident.get("weights_source", ""))
    if source.startswith("packaged:"):
        return None, source.split(":", 1)[1]
    if source and source not in ("in-memory", "file") and Path(source).is_file():
        return source, None
    raise MapError(
        f"{map_dir}: the map was built with a {ident.get('arch')!r} model from {source or 'an unknown source'}, "
        "which cannot be found; pass its weights (--weights / model=)"
    )


def load_map_model(manifest: dict[str, Any], map_dir: str | Path, weights: str | Path | None = None,
                   runtime: str | None = None) -> Any:
    """The model a map was built with: ``weights`` if given, else shipped or file weights named in the map;
    in the ONNX runtime where it can be (see the module docstring)."""
    if weights is not None:
        return load_inference_model(weights, runtime=runtime)
    path, arch = map_weights(manifest, map_dir)
    return load_inference_model(path, arch, runtime=runtime)


def resolve_runtime(runtime: str | None) -> str:
    """``runtime``, else ``$OREOS_RUNTIME``, else ``auto``; checked."""
    value = runtime if runtime is not None else (os.environ.get(RUNTIME_ENV) or "auto")
    if value not in RUNTIMES:
        where = f"${RUNTIME_ENV}" if runtime is None else "runtime"
        raise ConfigError(f"{where} is {value!r}; choose one of: {', '.join(RUNTIMES)}")
    return value


def load_inference_model(weights: str | Path | None = None, arch: str | None = None, *,
                         runtime: str | None = None) -> Any:
    """A model to localize with: the ONNX runtime of ``weights`` (or of the shipped ``arch``; default
    ``oreos-eq``, else ``oreos``) where its checked export exists, else the torch :func:`load_model`."""
    from oreos.errors import WeightsError
    from oreos.models.onnx_runtime import NoOnnxExport, OnnxUnavailable, inference_threads, load_onnx

    runtime = resolve_runtime(runtime)
    if runtime != "torch":
        from oreos.models.weights import default_weights_path

        if weights is not None:
            path = Path(weights).expanduser().resolve()
        else:  # the shipped model load_model would pick: arch's, else the first of DEFAULT_ARCHS shipped
            path = next((p for p in (default_weights_path(a) for a in ([arch] if arch else DEFAULT_ARCHS))
                         if p.is_file()), default_weights_path(arch or DEFAULT_ARCHS[0]))
        try:
            model = load_onnx(path)
        except WeightsError as exc:  # OnnxUnavailable, or a file torch refuses too (and says so more fully)
            if runtime == "onnx":
                raise WeightsError(f"no ONNX runtime for this model: {exc}") from None
            if isinstance(exc, OnnxUnavailable):  # a user's own weights have no export; a refused one is a warning
                (log.debug if isinstance(exc, NoOnnxExport) else log.warning)("using torch: %s", exc)
        else:
            if arch is not None and model.config.arch != arch:
                raise WeightsError(f"weights file {path} holds a {model.config.arch!r} model, not {arch!r}")
            model.weights_info["_source"] = str(path) if weights is not None else f"packaged:{model.config.arch}"
            return model
    model = load_model(weights, arch)
    torch_threads(inference_threads())
    return model


def torch_threads(n: int) -> None:
    """Run torch's inference at ``n`` intra-op threads and one inter-op thread, as the ONNX sessions run.

    A process-wide torch setting, made where a torch model is loaded to localize with (the Python API
    included; :func:`~oreos.models.onnx_runtime.set_inference_threads` for another count). Torch's inter-op
    threads can be set once, before its first parallel work: in a process that did such work already they
    stay as they are (a debug line)."""
    import torch

    torch.set_num_threads(int(n))
    if torch.get_num_interop_threads() != 1:
        try:
            torch.set_num_interop_threads(1)
        except RuntimeError as exc:  # torch's inter-op pool already started in this process
            log.debug("torch's inter-op threads stay %d: %s", torch.get_num_interop_threads(), exc)


def load_model(weights: str | Path | None = None, arch: str | None = None) -> DescriptorModel:
    """A torch model from a weights path, or the shipped default of ``arch`` (``oreos-eq``, else ``oreos``).

    The model remembers where it came from (``weights_info["_source"]``), so
    that a map built with it can find it again.
    """
    from oreos.errors import WeightsError
    from oreos.models.weights import load_default, load_weights

    if weights is not None:
        path = Path(weights).expanduser().resolve()
        model = load_weights(path, arch=arch)
        source = str(path)
    else:
        archs = [arch] if arch else list(DEFAULT_ARCHS)
        model = None
        errors = []
        for a in archs:
            try:
                model = load_default(a)
                source = f"packaged:{a}"
                break
            except WeightsError as exc:
                errors.append(str(exc))
        if model is None:
            raise WeightsError("; ".join(errors))
    info = getattr(model, "weights_info", None)
    if isinstance(info, dict):
        info["_source"] = source
    return model
