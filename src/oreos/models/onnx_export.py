"""Exporting a weights file's networks to ONNX for the torch-free runtime (:mod:`oreos.models.onnx_runtime`).

:func:`export_onnx` writes ``NAME.onnx`` (images -> ``v``, ``w``; for ``oreos`` also ``NAME.yaw.onnx``,
``(w_query, w_map)`` -> ``(cos, sin)``) beside ``NAME.safetensors`` and adds their record to
``NAME.json`` (``"onnx"``: each file's SHA-256 and ``exported_from_sha256``, the SHA-256 of the
safetensors file). Each ONNX file's metadata holds the architecture, the graph's name, that digest
and the constants the runtime needs (``oreos-eq``: the softmax temperature and ``fill_gaps``, whose
gap filling runs in numpy before the graph, :func:`oreos.models.numpy_ops.fill_vertical_gaps`).

The export is the TorchScript-based ``torch.onnx.export`` (``dynamo=False``, opset
:data:`ONNX_OPSET`, a dynamic batch axis) of the eval-mode model, batch norms folded: for the same
weights and the same torch and onnx versions its bytes are the same on every run (tested). Before
anything is written, the exported graphs are run in ONNX Runtime on seeded inputs and compared with
torch (:data:`EXPORT_TOLERANCE`): an export that does not reproduce the model is refused.

Needs torch and the ``onnx`` package (the ``dev`` extra); the runtime needs neither.
"""

from __future__ import annotations

import copy
import hashlib
import io
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from oreos import __version__
from oreos.errors import WeightsError
from oreos.models.onnx_runtime import (
    GRAPHS,
    ONNX_ARCHS,
    ONNX_FORMAT,
    ONNX_FORMAT_VERSION,
    load_onnx,
    onnx_paths,
)
from oreos.storage.atomic import atomic_write_bytes, atomic_write_json

log = logging.getLogger(__name__)

ONNX_OPSET = 17
EXPORT_TOLERANCE = 1e-4
"""Largest absolute difference of ``v``, ``w`` (and the yaw network's output) between ONNX Runtime and torch
that an export may show on its check inputs."""


def _graph_bytes(module: torch.nn.Module, args: tuple[torch.Tensor, ...], inputs: list[str], outputs: list[str],
                 meta: dict[str, str]) -> bytes:
    """``module`` exported to ONNX (batch axis dynamic), with ``meta`` as the model's metadata, serialised."""
    import onnx

    buf = io.BytesIO()
    axes = {name: {0: "batch"} for name in (*inputs, *outputs)}
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # the exporter's notes on constant folding and its deprecation
        torch.onnx.export(module, args, buf, dynamo=False, opset_version=ONNX_OPSET, input_names=inputs,
                          output_names=outputs, dynamic_axes=axes, do_constant_folding=True)
    proto = onnx.load_from_string(buf.getvalue())
    onnx.checker.check_model(proto)
    del proto.metadata_props[:]
    for key in sorted(meta):
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, meta[key]
    proto.doc_string = f"oreos {meta['arch']} {meta['graph']} graph, exported from weights {meta['weights_sha256']}"
    return proto.SerializeToString(deterministic=True)


def export_graphs(model: torch.nn.Module, weights_sha256: str) -> dict[str, bytes]:
    """Graph name -> the ONNX bytes of an eval-mode ``oreos-eq`` or ``oreos`` model (:data:`GRAPHS`)."""
    config = model.config
    if config.arch not in ONNX_ARCHS:
        raise WeightsError(f"no ONNX export for architecture {config.arch!r} (only {', '.join(ONNX_ARCHS)})")
    model = copy.deepcopy(model).eval()
    meta = {"format": ONNX_FORMAT, "arch": config.arch, "weights_sha256": weights_sha256, "oreos_version": __version__}
    images = torch.zeros(1, 1, config.rows, config.cols)
    if config.arch == "oreos-eq":
        gaps = int(model.fill_gaps)
        model.fill_gaps = 0  # filled in numpy before the graph: its data-dependent indexing stays out of ONNX
        with torch.no_grad():
            model(images)  # builds the eval-mode plan (folded batch norms) before tracing, not inside it
            temperature = float(model.temperature())
        meta.update(fill_gaps=str(gaps), temperature=repr(temperature))
        return {"describe": _graph_bytes(model, (images,), ["images"], ["v", "w"], dict(meta, graph="describe"))}
    w = torch.zeros(1, config.orient_dim)
    return {"describe": _graph_bytes(model, (images,), ["images"], ["v", "w"], dict(meta, graph="describe")),
            "yaw": _graph_bytes(model.yaw_net, (w, w), ["w_query", "w_map"], ["y"], dict(meta, graph="yaw"))}


def check_inputs(rows: int, cols: int, n: int = 3, seed: int = 0) -> np.ndarray:
    """``(n, rows, cols)`` seeded range images with empty pixels (a tenth), rings missing and some gaps of one
    or two rows: what the gap filling and the network see in real scans."""
    g = np.random.default_rng(seed)
    images = g.uniform(0.02, 0.6, (n, rows, cols)).astype(np.float32)
    images[g.random((n, rows, cols)) < 0.1] = 0.0
    images[:, 5::9] = 0.0
    images[:, 20:22, : cols // 3] = 0.0
    return images


def compare(onnx_model: Any, model: torch.nn.Module, images: np.ndarray) -> dict[str, float]:
    """Largest absolute differences between the ONNX runtime and the torch model on ``images`` (``v``, ``w``
    and, for a yaw network, its ``(cos, sin)`` output on pairs of the images' ``w``)."""
    v_o, w_o = onnx_model.describe(images)
    with torch.inference_mode():
        v_t, w_t = (t.numpy() for t in model(torch.from_numpy(images)[:, None]))
        out = {"v": float(np.abs(v_o - v_t).max()), "w": float(np.abs(w_o - w_t).max())}
        if "yaw" in onnx_model.sessions:
            wq, wm = w_t, w_t[::-1].copy()
            (y_o,) = onnx_model.sessions["yaw"].run(None, {"w_query": wq, "w_map": wm})
            y_t = model.yaw_output(torch.from_numpy(wq), torch.from_numpy(wm)).numpy()
            out["yaw"] = float(np.abs(y_o - y_t).max())
    return out


def export_onnx(weights: str | Path) -> dict[str, Any]:
    """Export ``NAME.safetensors``'s networks beside it and record them in ``NAME.json``; returns the record.

    The ONNX files and the JSON are written only after the export reproduced the torch model on
    :func:`check_inputs` within :data:`EXPORT_TOLERANCE` (each file whole or not at all)."""
    from oreos.models.weights import load_weights, read_sidecar, weight_paths

    st_path, json_path = weight_paths(weights)
    info = read_sidecar(st_path)
    model = load_weights(st_path)
    blobs = export_graphs(model, info["weights_sha256"])
    paths = onnx_paths(st_path, model.config.arch)
    entry = {
        "format": ONNX_FORMAT, "format_version": ONNX_FORMAT_VERSION, "exported_from_sha256": info["weights_sha256"],
        "opset": ONNX_OPSET, "exporter": f"torch {torch.__version__} (dynamo=False)",
        "graphs": {name: {"file": paths[name].name, "sha256": hashlib.sha256(blob).hexdigest(), "bytes": len(blob)}
                   for name, blob in blobs.items()},
    }
    assert set(entry["graphs"]) == set(GRAPHS[model.config.arch])
    staged = dict(info, onnx=entry)
    _check_staged(blobs, paths, staged, model)
    for name, blob in blobs.items():
        atomic_write_bytes(paths[name], blob)
    atomic_write_json(json_path, staged)
    return entry


def _check_staged(blobs: dict[str, bytes], paths: dict[str, Path], info: dict[str, Any], model: torch.nn.Module) -> None:
    """Load the export from a scratch folder exactly as the runtime will, and compare it with torch."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="oreos-onnx-") as tmp:
        st = Path(tmp) / paths["describe"].with_suffix(".safetensors").name
        for name, blob in blobs.items():
            (Path(tmp) / paths[name].name).write_bytes(blob)
        onnx_model = load_onnx(st, info)
        diffs = compare(onnx_model, model, check_inputs(model.config.rows, model.config.cols))
    worst = max(diffs.values())
    log.info("%s: ONNX export reproduces torch to %s", paths["describe"].name,
             ", ".join(f"{k} {v:.1e}" for k, v in diffs.items()))
    if not worst <= EXPORT_TOLERANCE:
        raise WeightsError(f"the ONNX export of {paths['describe'].with_suffix('').name} differs from torch by "
                           f"{worst:.2e} (> {EXPORT_TOLERANCE:g}): {diffs}; nothing was written")
