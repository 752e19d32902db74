"""Inference without torch: the shipped models' networks in ONNX Runtime, their maths in numpy.

``scripts/export_onnx.py`` (:mod:`oreos.models.onnx_export`) exports a weights file's network to
``NAME.onnx`` beside ``NAME.safetensors`` (and, for ``oreos``, its yaw network to
``NAME.yaw.onnx``), and records in ``NAME.json`` under ``"onnx"`` each file's SHA-256 and the
SHA-256 of the safetensors file it was exported from (``exported_from_sha256``); each ONNX file
also carries that digest, the architecture and its constants in its own metadata.

:func:`load_onnx` gives an :class:`OnnxModel` (``oreos-eq``: :class:`OnnxOreosEq`; ``oreos``:
:class:`OnnxOreos`) only when all of it agrees: the export is of the very weights the JSON
describes (``exported_from_sha256 == weights_sha256``), every ONNX file hashes to its recorded
SHA-256 and says it was exported from those weights; anything else is an :class:`OnnxUnavailable`
naming the reason, and the caller (:func:`oreos.models.loading.load_inference_model`) falls back to
torch with a log line. The model has the torch model's identity (``config``, ``weights_info``), so
a map built with either is localized with either; its methods take and give float32 numpy arrays.

Sessions run on the CPU with :func:`inference_threads` intra-op threads (1 unless set by
:func:`set_inference_threads`) and 1 inter-op thread.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any

import numpy as np

from oreos.errors import ConfigError, WeightsError
from oreos.models import numpy_ops
from oreos.models.config import ModelConfig
from oreos.storage.validation import sha256_file

log = logging.getLogger(__name__)

ONNX_FORMAT = "oreos-onnx"
ONNX_FORMAT_VERSION = 1
ONNX_ARCHS: tuple[str, ...] = ("oreos-eq", "oreos")
"""Architectures with an ONNX runtime here (LocNet is not: a baseline, localized through torch)."""
GRAPHS: dict[str, tuple[str, ...]] = {"oreos-eq": ("describe",), "oreos": ("describe", "yaw")}
"""The ONNX graphs of each architecture: ``describe`` (images -> v, w) and ``yaw`` (w_query, w_map -> (cos, sin))."""

_THREADS: list[int | None] = [None]


class OnnxUnavailable(WeightsError):
    """Why a weights file's ONNX export cannot be used (the caller falls back to torch)."""


class NoOnnxExport(OnnxUnavailable):
    """The weights have no ONNX export at all (a user's own weights; the caller uses torch, no warning)."""


def set_inference_threads(n: int) -> None:
    """CPU threads of the networks: intra-op threads of the ONNX sessions made from now on, and torch's
    (now, if torch is loaded, and whenever :func:`oreos.models.loading.load_inference_model` loads a torch model)."""
    if int(n) < 1:
        raise ConfigError(f"threads must be >= 1, got {n}")
    _THREADS[0] = int(n)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(int(n))


def inference_threads() -> int:
    """The thread count of :func:`set_inference_threads` (1 where it was never called)."""
    return _THREADS[0] or 1


def onnx_paths(weights: str | Path, arch: str) -> dict[str, Path]:
    """Graph name -> where the export of ``NAME.safetensors`` puts it (``NAME.onnx``, ``NAME.yaw.onnx``)."""
    from oreos.models.weights import weight_paths

    st, _ = weight_paths(weights)
    stem = st.with_suffix("")
    return {g: stem.with_name(stem.name + (".onnx" if g == "describe" else f".{g}.onnx")) for g in GRAPHS[arch]}


def _session(path: Path) -> Any:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = inference_threads()
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.log_severity_level = 3  # errors only: warnings would reach the user's terminal, not the log
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")  # no busy-waiting on a shared machine
    return ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])


def check_onnx_entry(info: dict[str, Any], json_path: Path | str) -> dict[str, Any]:
    """The ``"onnx"`` entry of a weights description, checked: its format, its graphs, and that it was exported
    from the weights the description names. :class:`OnnxUnavailable` otherwise."""
    entry = info.get("onnx")
    arch = info.get("arch")
    if entry is None:
        raise NoOnnxExport(f"{json_path} names no ONNX export (scripts/export_onnx.py makes one)")
    if arch not in ONNX_ARCHS:
        raise NoOnnxExport(f"{json_path}: no ONNX runtime for architecture {arch!r} (only {', '.join(ONNX_ARCHS)})")
    if not isinstance(entry, dict) or entry.get("format") != ONNX_FORMAT or entry.get("format_version") != ONNX_FORMAT_VERSION:
        raise OnnxUnavailable(f"{json_path}: its onnx entry is not an {ONNX_FORMAT} v{ONNX_FORMAT_VERSION} record")
    if entry.get("exported_from_sha256") != info.get("weights_sha256"):
        raise OnnxUnavailable(
            f"{json_path}: the ONNX export was made from other weights (SHA-256 "
            f"{str(entry.get('exported_from_sha256'))[:16]}..., the weights are {str(info.get('weights_sha256'))[:16]}...); "
            "export it again (scripts/export_onnx.py)")
    graphs = entry.get("graphs")
    if not isinstance(graphs, dict) or set(graphs) != set(GRAPHS[arch]) or not all(
            isinstance(g, dict) and isinstance(g.get("file"), str) and isinstance(g.get("sha256"), str)
            for g in graphs.values()):
        raise OnnxUnavailable(f"{json_path}: its onnx entry must list the graphs {list(GRAPHS[arch])} with file and sha256")
    return entry


def load_onnx(weights: str | Path, info: dict[str, Any] | None = None) -> OnnxModel:
    """The ONNX runtime of the weights file ``weights`` (``NAME.safetensors``; the ONNX files beside it), checked
    as the module docstring says; :class:`OnnxUnavailable` (a :class:`WeightsError`) when it cannot be used."""
    from oreos.models.weights import read_sidecar, weight_paths

    st_path, json_path = weight_paths(weights)
    info = read_sidecar(st_path) if info is None else info
    entry = check_onnx_entry(info, json_path)
    try:
        import onnxruntime  # noqa: F401
    except ImportError as exc:
        raise OnnxUnavailable(f"onnxruntime cannot be imported ({exc})") from None
    try:
        config = ModelConfig.from_dict(info["model_config"], f"{json_path}: model_config")
    except ConfigError as exc:
        raise WeightsError(str(exc)) from None
    sessions: dict[str, Any] = {}
    meta: dict[str, str] = {}
    for name, graph in entry["graphs"].items():
        path = st_path.with_name(Path(graph["file"]).name)
        if not path.is_file():
            raise OnnxUnavailable(f"{path} not found (named in {json_path.name})")
        if sha256_file(path) != graph["sha256"]:
            raise OnnxUnavailable(f"{path} is corrupt or was replaced: its SHA-256 does not match {json_path.name}")
        try:
            sessions[name] = _session(path)
        except Exception as exc:  # onnxruntime raises its own exception types
            raise OnnxUnavailable(f"{path}: onnxruntime cannot load it ({' '.join(str(exc).split())[:200]})") from None
        got = dict(sessions[name].get_modelmeta().custom_metadata_map)
        if got.get("weights_sha256") != info["weights_sha256"] or got.get("arch") != config.arch or got.get("graph") != name:
            raise OnnxUnavailable(f"{path} says it is the {got.get('graph')!r} graph of {got.get('arch')!r} weights "
                                  f"{str(got.get('weights_sha256'))[:16]}..., not of {json_path.name}'s")
        meta.update(got)
    cls = OnnxOreosEq if config.arch == "oreos-eq" else OnnxOreos
    model = cls(config, dict(info), sessions, meta)
    log.debug("%s: ONNX runtime (%s, %d thread%s)", st_path.name, ", ".join(sorted(sessions)), inference_threads(),
             "s" if inference_threads() > 1 else "")
    return model


class OnnxModel:
    """A shipped model's network in ONNX Runtime: ``describe`` (numpy in, numpy out) and the torch model's identity.

    ``config``, ``weights_info``, ``has_yaw`` and ``eval()`` are those of the torch model loaded from the same
    weights, so that a map and a localizer take one for the other (:func:`oreos.map.describe.model_identity`).
    """

    runtime = "onnx"
    training = False
    has_yaw = True

    def __init__(self, config: ModelConfig, weights_info: dict[str, Any], sessions: dict[str, Any],
                 meta: dict[str, str]) -> None:
        self.config = config
        self.weights_info = weights_info
        self.sessions = sessions
        self.meta = meta

    def eval(self) -> OnnxModel:
        return self

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.config.arch!r}, weights {str(self.weights_info.get('weights_sha256'))[:12]})"

    def _images(self, images: np.ndarray) -> np.ndarray:
        x = np.asarray(images, dtype=np.float32)
        if x.ndim == 3:
            x = x[:, None]
        if x.ndim != 4 or x.shape[1:] != (1, self.config.rows, self.config.cols):
            raise ConfigError(f"{self.config.arch} expects images of shape (B, 1, {self.config.rows}, "
                              f"{self.config.cols}), got {x.shape}")
        return np.ascontiguousarray(x)

    def describe(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(v, w)`` float32 of a ``(B, rows, cols)`` (or ``(B, 1, rows, cols)``) batch of normalised range images."""
        v, w = self.sessions["describe"].run(None, {"images": self._images(images)})
        return v, w


class OnnxOreosEq(OnnxModel):
    """``oreos-eq`` in ONNX Runtime: the input's gaps filled in numpy (``fill_gaps``), the network in the
    session, the correlation, yaw and confidence in numpy (:mod:`oreos.models.numpy_ops`)."""

    def __init__(self, config: ModelConfig, weights_info: dict[str, Any], sessions: dict[str, Any],
                 meta: dict[str, str]) -> None:
        super().__init__(config, weights_info, sessions, meta)
        try:
            self.fill_gaps = int(meta["fill_gaps"])
            self._temperature = float(meta["temperature"])
        except (KeyError, ValueError):
            raise OnnxUnavailable(f"the ONNX export of {config.arch} lacks its fill_gaps or temperature metadata") from None
        if not 0 < self._temperature <= 1 or not 0 <= self.fill_gaps < config.rows:
            raise OnnxUnavailable(f"the ONNX export of {config.arch} has temperature {self._temperature}, "
                                  f"fill_gaps {self.fill_gaps}: out of range")

    @property
    def w_cols(self) -> int:
        return self.config.cols

    @property
    def deg_per_w_col(self) -> float:
        return 360.0 / self.w_cols

    def temperature(self) -> float:
        return self._temperature

    def describe(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = numpy_ops.fill_vertical_gaps(self._images(images), self.fill_gaps)
        v, w = self.sessions["describe"].run(None, {"images": x})
        return v, w

    def correlation(self, w_query: np.ndarray, w_map: np.ndarray, *, map_normalized: bool = False) -> np.ndarray:
        """Correlation curves ``(B, cols)`` of query against map over all column shifts (see the torch model's)."""
        wq, wm = _batch(w_query), _batch(w_map)
        if wq.shape[-2:] != (self.config.orient_dim, self.w_cols):
            raise ConfigError(f"orientation descriptor must be (B, {self.config.orient_dim}, {self.w_cols}), "
                              f"got {np.shape(w_query)}")
        wm = wm if map_normalized else numpy_ops.normalize_orientation(wm)
        return numpy_ops.circular_correlation(numpy_ops.normalize_orientation(wq), wm)

    def yaw_from_correlation(self, corr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return numpy_ops.yaw_from_correlation(corr, self.deg_per_w_col, self._temperature)

    def estimate_yaw(self, w_query: np.ndarray, w_map: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Yaw difference ``delta_deg (B,)`` in [-180, 180) and a confidence ``(B,)`` in [0, 1]."""
        return self.yaw_from_correlation(self.correlation(w_query, w_map))


class OnnxOreos(OnnxModel):
    """The faithful ``oreos`` in ONNX Runtime: descriptor network and yaw network, each a session."""

    def estimate_yaw(self, w_query: np.ndarray, w_map: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        wq = np.asarray(w_query, dtype=np.float32).reshape(-1, self.config.orient_dim)
        wm = np.asarray(w_map, dtype=np.float32).reshape(-1, self.config.orient_dim)
        if len(wq) != len(wm):
            wq, wm = np.broadcast_arrays(wq, wm)
        (y,) = self.sessions["yaw"].run(None, {"w_query": np.ascontiguousarray(wq), "w_map": np.ascontiguousarray(wm)})
        return numpy_ops.yaw_from_output(y)


def _batch(w: np.ndarray) -> np.ndarray:
    w = np.asarray(w, dtype=np.float32)
    if w.ndim == 2:
        return w[None]
    if w.ndim != 3:
        raise ConfigError(f"orientation descriptor must be (B, C, cols) or (C, cols), got {w.shape}")
    return w


def is_onnx(model: Any) -> bool:
    """Whether ``model`` runs in this runtime (numpy in and out) rather than torch."""
    return getattr(model, "runtime", None) == "onnx"

