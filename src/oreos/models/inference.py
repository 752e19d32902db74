"""One inference interface over both runtimes: numpy arrays in and out, torch imported only for a torch model.

The map and localization stages describe scans and estimate yaw through these functions, whether the
model is the torch-free ONNX runtime (:mod:`oreos.models.onnx_runtime`, whose methods take numpy) or a
torch :class:`~oreos.models.base.DescriptorModel` (a user's own weights or a model in memory, whose
methods take tensors: converted here, under ``torch.inference_mode``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from oreos.models.onnx_runtime import is_onnx


def _tensor(a: np.ndarray) -> Any:
    """``a`` as a torch tensor sharing its memory; a copy of a read-only array (a map's memory map, a broadcast
    view), which torch may not share."""
    import torch

    a = np.ascontiguousarray(a)
    return torch.from_numpy(a if a.flags.writeable else a.copy())


def describe(model: Any, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(v, w)`` float32 of a ``(B, rows, cols)`` batch of normalised range images."""
    images = np.ascontiguousarray(images, dtype=np.float32)
    if is_onnx(model):
        return model.describe(images)
    import torch

    with torch.inference_mode():
        v, w = model(_tensor(images)[:, None])
        return v.float().numpy(), w.float().numpy()


def correlation(model: Any, w_query: np.ndarray, w_map: np.ndarray, *, map_normalized: bool = False) -> np.ndarray:
    """The model's correlation curves ``(B, cols')`` of ``w_query`` against ``w_map`` (float32)."""
    if is_onnx(model):
        return model.correlation(w_query, w_map, map_normalized=map_normalized)
    import torch

    with torch.inference_mode():
        wq, wm = _tensor(np.asarray(w_query, np.float32)), _tensor(np.asarray(w_map, np.float32))
        return model.correlation(wq, wm, map_normalized=map_normalized).float().numpy()


def yaw_from_correlation(model: Any, corr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(delta_deg, confidence)`` float64 ``(B,)`` read from correlation curves the model made."""
    if is_onnx(model):
        delta, conf = model.yaw_from_correlation(corr)
    else:
        import torch

        with torch.inference_mode():
            delta, conf = (t.float().numpy() for t in model.yaw_from_correlation(_tensor(np.asarray(corr))))
    return np.asarray(delta, np.float64), np.asarray(conf, np.float64)


def estimate_yaw(model: Any, w_query: np.ndarray, w_map: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(delta_deg, confidence)`` float64 ``(B,)`` of ``w_query`` (one, or one a pair) against ``B`` map ``w``."""
    w_map = np.asarray(w_map, np.float32)
    w_query = np.broadcast_to(np.asarray(w_query, np.float32), w_map.shape)
    if is_onnx(model):
        delta, conf = model.estimate_yaw(w_query, w_map)
    else:
        import torch

        with torch.inference_mode():
            out = model.estimate_yaw(_tensor(w_query), _tensor(w_map))
            delta, conf = (t.float().numpy() for t in out)
    return np.asarray(delta, np.float64), np.asarray(conf, np.float64)
