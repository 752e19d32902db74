"""``oreos-eq``: a yaw-equivariant orientation descriptor and a yaw-invariant place descriptor.

A yaw rotation of a scan is exactly a circular shift of its range image's
columns (:mod:`oreos.sensors.projection`). This architecture is built so that the shift
passes through the network exactly:

* **Trunk.** Convolutions that are circular along azimuth and zero-padded along
  the rows, with stride 2 on the rows only: the column stride of the whole
  network is 1 (:attr:`OreosEq.column_stride`), so the trunk commutes with a
  roll of the input by *any* whole number of columns, not only by multiples of
  a stride. The circular padding of the trunk is done once, on the one-channel
  input, with a halo as wide as the trunk's column receptive field; each
  convolution then runs "valid" along the columns. That is mathematically the
  same as circular padding at every layer, and cheaper.
* **Orientation descriptor** ``w``: ``(B, C_w, cols)``, one feature vector per
  column, made zero-mean over azimuth and L2-normalised over the whole map so
  that the circular cross-correlation of two descriptors lies in [-1, 1].
  Rolling the input by ``k`` columns rolls ``w`` by exactly ``k`` columns.
* **Yaw.** The argmax of the circular cross-correlation of ``w_query`` and
  ``w_map`` over azimuth (``torch.fft``), refined below one column by a
  parabola through the peak and its two neighbours. The correlation peaks at
  shift ``s`` when ``w_query == roll(w_map, s)``, and by the pair convention
  ``query_image == roll(map_image, delta / deg_per_col)``, so
  ``delta = s * 360 / cols`` (wrapped to [-180, 180)). The confidence is the
  softmax probability mass (at the learned temperature) within
  :data:`CONFIDENCE_HALF_WIDTH_COLS` columns of the peak; ``yaw_loss`` trains
  exactly that softmax, so the confidence estimates the probability that the
  yaw is right to within a degree.
* **Place descriptor** ``v``: the trunk's features, expanded by a 1x1
  convolution and GeM-pooled over azimuth (per row band), then a linear layer
  and L2 normalisation. Pooling over all columns makes ``v`` invariant to yaw by
  construction (up to float rounding of the sum).
* **Loss** (:meth:`OreosEq.yaw_loss`): cross-entropy of ``softmax(corr / T)``
  over the ``cols`` shifts against a circular Gaussian soft label centred on the
  true, fractional shift.

In eval mode the batch norms are folded into the convolutions on the fly, and
the activations run in ``channels_last`` layout (measured faster here).

This module holds the model (:class:`OreosEq`) and its options; its layers, their
eval-mode fusion and the GeM pooling are in :mod:`oreos.models.eq_layers`, the
circular maths (normalisation, correlation, peak, soft label) in
:mod:`oreos.models.circular`.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from oreos.errors import ConfigError
from oreos.models.base import DescriptorModel, ModelConfig
from oreos.models.circular import (  # noqa: F401 (re-exported: the names were first defined here)
    as_orientation_batch,
    circular_correlation,
    circular_soft_label,
    normalize_orientation,
    parabolic_peak,
    wrap_deg_t,
)
from oreos.models.eq_layers import (
    GEM_EPS,
    CircularConvBN,
    fused_heads,
    gem_over_azimuth,
    trunk_out_rows,
)
from oreos.models.gaps import fill_vertical_gaps
from oreos.models.numpy_ops import CONFIDENCE_HALF_WIDTH_COLS

log = logging.getLogger(__name__)

ARCH = "oreos-eq"

DEFAULT_EXTRA: dict[str, Any] = {
    # Output channels of the trunk's convolutions (each halves the rows).
    "trunk_channels": [8, 16, 32, 32, 64],
    # Column dilation of each trunk convolution (kernel 3x3): a wider azimuth context for free.
    "trunk_col_dilations": [1, 1, 1, 2, 4],
    # Hidden channels of the orientation head (1x1 conv, then a circular 1-D conv).
    "orient_hidden": 32,
    "orient_kernel": 5,
    # Channels the place head expands the trunk to before GeM pooling over azimuth.
    "place_hidden": 256,
    # Initial temperature of the correlation softmax (learned).
    "temperature": 0.05,
    # Standard deviation, in columns, of the soft label of yaw_loss.
    "label_sigma_cols": 1.0,
    "yaw_loss_weight": 1.0,
    # Vertical gaps of the input filled before the trunk (oreos.models.gaps): the farthest row an empty pixel
    # takes a return from (0: none). 2 closes missing rings and dropped returns; older weights have 0.
    "fill_gaps": 0,
}


class OreosEq(DescriptorModel):
    """Yaw-equivariant ``w`` (per-column map) and yaw-invariant ``v`` (GeM over azimuth).

    Built from a :class:`ModelConfig` with ``arch == "oreos-eq"``;
    ``config.place_dim`` is the size of ``v`` (at most 256), ``config.orient_dim``
    the number of channels of ``w`` (``w`` has ``config.cols`` columns). The
    architecture's knobs live in ``config.extra`` (defaults :data:`DEFAULT_EXTRA`).
    """

    column_stride: int = 1
    """Columns of the input per column of ``w``; 1, so any integer roll is exact."""
    preprocessing_options: tuple[str, ...] = ("fill_gaps",)
    """Options of ``config.extra`` that change only the input's preprocessing, no weight (fine-tuning may set them)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        if config.arch != ARCH:
            raise ConfigError(f"OreosEq needs a ModelConfig with arch={ARCH!r}, got arch={config.arch!r}")
        if not 1 <= config.place_dim <= 256:
            raise ConfigError(f"place_dim must be in 1..256 for {ARCH}, got {config.place_dim}")
        if config.orient_dim < 1:
            raise ConfigError(f"orient_dim (channels of w) must be >= 1, got {config.orient_dim}")
        if config.rows < 2 or config.cols < 8:
            raise ConfigError(f"image size {config.rows}x{config.cols} is too small for {ARCH}")
        unknown = set(config.extra) - set(DEFAULT_EXTRA)
        if unknown:
            raise ConfigError(f"unknown {ARCH} option(s) in config.extra: {sorted(unknown)}")
        extra = {**DEFAULT_EXTRA, **config.extra}
        channels = [int(c) for c in extra["trunk_channels"]]
        dilations = [int(d) for d in extra["trunk_col_dilations"]]
        if len(channels) != len(dilations) or not channels:
            raise ConfigError("trunk_channels and trunk_col_dilations must be non-empty lists of equal length")
        self.config = config
        self.extra = extra

        layers = []
        c_in = 1
        for c_out, dil in zip(channels, dilations):
            layers.append(CircularConvBN(c_in, c_out, row_stride=2, col_dilation=dil))
            c_in = c_out
        self.trunk = nn.ModuleList(layers)
        self.col_halo = sum(layer.col_halo for layer in layers)
        if self.col_halo > config.cols:
            raise ConfigError(f"trunk column halo {self.col_halo} exceeds the image width {config.cols}")
        self.trunk_rows = trunk_out_rows(config.rows, len(layers))

        hid = int(extra["orient_hidden"])
        k = int(extra["orient_kernel"])
        if k % 2 != 1:
            raise ConfigError(f"orient_kernel must be odd, got {k}")
        ph = int(extra["place_hidden"])
        # Both heads start with a linear map of each column's (channels x rows') features,
        # written as a (rows', 1) convolution so that the channels_last trunk output needs no copy.
        self.orient_in = nn.Conv2d(c_in, hid, (self.trunk_rows, 1))
        self.orient_out = nn.Conv1d(hid, config.orient_dim, k)
        self.orient_pad = k // 2
        self.place_expand = nn.Conv2d(c_in, ph, (self.trunk_rows, 1), bias=False)
        self.place_bn = nn.BatchNorm2d(ph)
        self.place_fc = nn.Linear(ph, config.place_dim)

        self.log_temperature = nn.Parameter(torch.tensor(math.log(float(extra["temperature"]))))
        self.label_sigma_cols = float(extra["label_sigma_cols"])
        self.yaw_loss_weight = float(extra["yaw_loss_weight"])
        self.fill_gaps = int(extra["fill_gaps"])
        if not 0 <= self.fill_gaps < config.rows:
            raise ConfigError(f"fill_gaps must be in 0..{config.rows - 1} rows, got {self.fill_gaps}")

    # ------------------------------------------------------------------ forward
    @property
    def w_cols(self) -> int:
        """Columns of ``w``."""
        return self.config.cols // self.column_stride

    @property
    def deg_per_w_col(self) -> float:
        return 360.0 / self.w_cols

    def temperature(self) -> torch.Tensor:
        return self.log_temperature.clamp(math.log(1e-3), math.log(1.0)).exp()

    def _check_images(self, images: torch.Tensor) -> None:
        if images.ndim != 4 or images.shape[1] != 1:
            raise ConfigError(f"{ARCH} expects images of shape (B, 1, rows, cols), got {tuple(images.shape)}")
        if images.shape[2] != self.config.rows or images.shape[3] != self.config.cols:
            raise ConfigError(
                f"{ARCH} was built for {self.config.rows}x{self.config.cols} range images, "
                f"got {images.shape[2]}x{images.shape[3]}"
            )

    def _fast_path(self) -> bool:
        return not self.training and not torch.is_grad_enabled()

    def _inference_plan(self) -> dict[str, Any]:
        """Batch norms folded into the convolutions, cached until a parameter or buffer changes."""
        plan = getattr(self, "_plan", None)
        if plan is not None:
            key = tuple((t.data_ptr(), t._version) for t in plan["tensors"])
            if key == plan["key"]:
                return plan
        tensors = [*self.parameters(), *self.buffers()]
        with torch.inference_mode(False), torch.no_grad():
            heads = fused_heads(self.orient_in, self.place_expand, self.place_bn)
            plan = {
                "tensors": tensors,
                "key": tuple((t.data_ptr(), t._version) for t in tensors),
                "trunk": [layer.fused() for layer in self.trunk],
                "heads": heads,
                "hid": self.orient_in.out_channels,
            }
        object.__setattr__(self, "_plan", plan)  # not a submodule: never saved
        return plan

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """Trunk features ``(B, C, rows', cols)``: equivariant to column rolls."""
        self._check_images(images)
        images = fill_vertical_gaps(images, self.fill_gaps)
        if self._fast_path():
            # Eval mode: batch norm is affine, so one halo on the input is exactly the
            # same as circular padding at every layer, and cheaper.
            h = self.col_halo
            x = torch.cat([images[..., -h:], images, images[..., :h]], dim=-1)
            x = x.contiguous(memory_format=torch.channels_last)
            for conv in self._inference_plan()["trunk"]:
                x = F.relu_(conv(x))
        else:
            # Training: each layer pads itself, so batch statistics see each column once
            # (a shared halo would count the halo columns twice and break equivariance).
            x = images
            for layer in self.trunk:
                x = layer(x)
        return x

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``v (B, place_dim)`` L2-normalised and ``w (B, orient_dim, cols)`` (see :func:`normalize_orientation`)."""
        f = self.features(images)
        if self._fast_path():
            plan = self._inference_plan()
            both = plan["heads"](f)[:, :, 0, :]
            h, x = F.relu(both[:, : plan["hid"]]), both[:, plan["hid"]:].clamp_min(GEM_EPS)
        else:
            h = F.relu(self.orient_in(f))[:, :, 0, :]
            x = F.relu(self.place_bn(self.place_expand(f)))[:, :, 0, :].clamp_min(GEM_EPS)
        return self._place(x), self._orientation(h)

    def _orientation(self, h: torch.Tensor) -> torch.Tensor:
        p = self.orient_pad
        if p:
            h = torch.cat([h[..., -p:], h, h[..., :p]], dim=-1)
        return normalize_orientation(self.orient_out(h))

    def _place(self, x: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.place_fc(gem_over_azimuth(x)), dim=-1)

    # ---------------------------------------------------------------- yaw
    def correlation(self, w_query: torch.Tensor, w_map: torch.Tensor, *, map_normalized: bool = False) -> torch.Tensor:
        """Correlation curve ``(B, cols')`` of query against map over all column shifts.

        ``map_normalized``: ``w_map`` is this model's own output (a map's stored ``w``), already
        normalised (:func:`normalize_orientation`; float16 storage leaves its norm within 1e-3 of 1), so
        it is not normalised again (1 of 2.3 ms when 50 places are re-ranked).
        """
        wq, wm = as_orientation_batch(w_query), as_orientation_batch(w_map)
        if wq.shape[-2:] != (self.config.orient_dim, self.w_cols):
            raise ConfigError(
                f"orientation descriptor must be (B, {self.config.orient_dim}, {self.w_cols}), "
                f"got {tuple(w_query.shape)}"
            )
        wm = wm.float() if map_normalized else normalize_orientation(wm.float())
        return circular_correlation(normalize_orientation(wq.float()), wm)

    def estimate_yaw(self, w_query: torch.Tensor, w_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Yaw difference ``delta_deg (B,)`` in [-180, 180) and a confidence ``(B,)`` in [0, 1].

        ``w_query`` and ``w_map`` are ``(B, C, cols')`` or ``(C, cols')`` (a
        single one broadcasts against a batch), any float dtype (``float16``
        as stored in a map is fine).
        """
        with torch.no_grad():
            return self.yaw_from_correlation(self.correlation(w_query, w_map))

    def yaw_from_correlation(self, corr: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`estimate_yaw` from correlation curves ``(B, cols')`` already computed (re-ranking has them)."""
        with torch.no_grad():
            idx, offset = parabolic_peak(corr)
            delta = wrap_deg_t((idx.float() + offset) * self.deg_per_w_col)
            prob = torch.softmax(corr / self.temperature(), dim=-1)
            n = corr.shape[-1]
            window = torch.arange(-CONFIDENCE_HALF_WIDTH_COLS, CONFIDENCE_HALF_WIDTH_COLS + 1, device=corr.device)
            near = (idx[:, None] + window[None, :]) % n
            conf = prob.gather(-1, near).sum(dim=-1).clamp(0.0, 1.0)
        return delta, conf

    def yaw_loss(self, w_query: torch.Tensor, w_map: torch.Tensor, delta_deg: torch.Tensor) -> torch.Tensor:
        """Cross-entropy of ``softmax(corr / T)`` against a soft label at the true shift.

        The true shift of the correlation peak is ``delta_deg / deg_per_col``
        columns (fractional, circular).
        """
        corr = self.correlation(w_query, w_map)
        delta = torch.as_tensor(delta_deg, dtype=torch.float32, device=corr.device).reshape(-1)
        if delta.shape[0] != corr.shape[0]:
            raise ConfigError(f"yaw_loss got {delta.shape[0]} yaw targets for {corr.shape[0]} pairs")
        target = torch.remainder(delta / self.deg_per_w_col, float(self.w_cols))
        label = circular_soft_label(target, self.w_cols, self.label_sigma_cols)
        logp = torch.log_softmax(corr / self.temperature(), dim=-1)
        return self.yaw_loss_weight * (-(label * logp).sum(dim=-1).mean())

    # ------------------------------------------------------------ storage
    @staticmethod
    def pack_orientation(w: torch.Tensor | np.ndarray) -> np.ndarray:
        """``w`` as stored in a map: float16 (the correlation is unchanged to ~1e-3)."""
        arr = w.detach().cpu().numpy() if isinstance(w, torch.Tensor) else np.asarray(w)
        return arr.astype(np.float16)

    def descriptor_bytes(self) -> dict[str, int]:
        """Bytes per place of ``v`` (float32) and of ``w`` (packed float16)."""
        return {"v": 4 * self.config.place_dim, "w": 2 * self.config.orient_dim * self.w_cols}

