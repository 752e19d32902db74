"""The faithful OREOS descriptor network (Schaupp et al., IROS 2019), arch ``oreos``.

A VGG-style CNN (3x3 filters) of three convolution blocks, each followed by
max pooling, with PReLU activations (applied after the pooling); the pooling is asymmetric (it shrinks
the 900 azimuth columns faster than the 64 rows), and two fully connected
layers map the features to two 64-d vectors: the place descriptor ``v``
(L2-normalised) and the orientation descriptor ``w``. A separate two-layer
:class:`~oreos.models.yaw.YawNet` regresses ``(cos, sin)`` of the yaw
difference from ``(w_query, w_map)``.

The paper gives no layer sizes; ours (defaults below, all in
``ModelConfig.extra``) are chosen so that one scan is described in a few
milliseconds on a laptop CPU. Convolutions pad the azimuth circularly (the
range image wraps around) and the rows with zeros.

Input: ``(B, 1, rows, cols)`` normalised range images from
:func:`oreos.sensors.projection.normalize_range` (range / max range through the
paper's 16-bit conversion, empty pixels 0).
"""

from __future__ import annotations

import copy
import logging
from dataclasses import replace
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from oreos.errors import ConfigError
from oreos.models.base import DescriptorModel, ModelConfig
from oreos.models.yaw import YawNet, orientation_loss, yaw_from_output

log = logging.getLogger(__name__)

DEFAULTS: dict[str, Any] = {
    "channels": [8, 32, 64],
    "pools": [[2, 4], [2, 5], [2, 3]],
    "fc_hidden": 256,
    "yaw_hidden": 256,
    "circular": True,
}
"""Default ``ModelConfig.extra`` of the ``oreos`` architecture (64 x 900 input)."""


class ConvBlock(nn.Module):
    """3x3 convolution (azimuth padded circularly), batch norm, max pooling, PReLU.

    Pooling before the activation is as cheap as it gets (PReLU runs on 8-15x
    fewer pixels) and equals pool-after-PReLU while the PReLU slopes are >= 0.
    """

    def __init__(self, c_in: int, c_out: int, pool: tuple[int, int], circular: bool) -> None:
        super().__init__()
        self.circular = circular
        self.conv = nn.Conv2d(c_in, c_out, 3, padding=(1, 0) if circular else 1, bias=False)
        self.bn: nn.Module = nn.BatchNorm2d(c_out)
        self.act = nn.PReLU(c_out)
        self.pool = nn.MaxPool2d(pool)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.circular:
            x = torch.cat([x[..., -1:], x, x[..., :1]], dim=-1)
        return self.act(self.pool(self.bn(self.conv(x))))

    def fuse(self) -> None:
        """Fold the (eval-mode) batch norm into the convolution."""
        if isinstance(self.bn, nn.BatchNorm2d):
            self.conv = fuse_conv_bn_eval(self.conv.eval(), self.bn.eval())
            self.bn = nn.Identity()


def model_extra(config: ModelConfig) -> dict[str, Any]:
    """The architecture's hyper-parameters: :data:`DEFAULTS` updated by ``config.extra``."""
    unknown = set(config.extra) - set(DEFAULTS)
    if unknown:
        raise ConfigError(f"unknown oreos model option(s) {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    extra = dict(DEFAULTS)
    extra.update(config.extra)
    return extra


class OreosNet(DescriptorModel):
    """Descriptor CNN plus yaw network; see the module docstring."""

    has_yaw = True

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        extra = model_extra(config)
        self.config = replace(config, extra=copy.deepcopy(extra))
        channels = [int(c) for c in extra["channels"]]
        pools = [(int(p[0]), int(p[1])) for p in extra["pools"]]
        if len(channels) != len(pools) or not channels:
            raise ConfigError(f"oreos: 'channels' {channels} and 'pools' {pools} must have the same non-zero length")
        h, w = config.rows, config.cols
        for ph, pw in pools:
            if h % ph or w % pw:
                raise ConfigError(
                    f"oreos: image {config.rows}x{config.cols} cannot be max-pooled by {pools} "
                    f"without a remainder (at {h}x{w} by {ph}x{pw})"
                )
            h, w = h // ph, w // pw
        blocks = []
        c_in = 1
        for c_out, pool in zip(channels, pools):
            blocks.append(ConvBlock(c_in, c_out, pool, bool(extra["circular"])))
            c_in = c_out
        self.blocks = nn.Sequential(*blocks)
        self.feature_shape = (c_in, h, w)
        hidden = int(extra["fc_hidden"])
        self.fc1 = nn.Linear(c_in * h * w, hidden)
        self.fc_act = nn.PReLU(hidden)
        self.fc2 = nn.Linear(hidden, config.place_dim + config.orient_dim)
        self.yaw_net = YawNet(config.orient_dim, int(extra["yaw_hidden"]))
        self._channels_last = False
        self.fused = False
        self.use_channels_last(True)

    def use_channels_last(self, on: bool = True) -> OreosNet:
        """Run the convolutions in channels_last memory format (about 2x faster on CPU)."""
        self._channels_last = on
        self.to(memory_format=torch.channels_last if on else torch.contiguous_format)
        return self

    def check_input(self, images: torch.Tensor) -> None:
        """Raise :class:`ConfigError` unless ``images`` is ``(B, 1, rows, cols)``."""
        expected = (1, self.config.rows, self.config.cols)
        if images.ndim != 4 or tuple(images.shape[1:]) != expected:
            raise ConfigError(
                f"oreos model expects images of shape (B, {expected[0]}, {expected[1]}, {expected[2]}), "
                f"got {tuple(images.shape)}"
            )

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        self.check_input(images)
        x = images
        if self._channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        x = self.blocks(x)
        x = self.fc2(self.fc_act(self.fc1(x.flatten(1))))
        v = F.normalize(x[:, : self.config.place_dim], dim=1)
        w = x[:, self.config.place_dim :]
        return v, w

    def yaw_output(self, w_query: torch.Tensor, w_map: torch.Tensor) -> torch.Tensor:
        """Raw ``(B, 2)`` output ``(~cos, ~sin)`` of the yaw network."""
        return self.yaw_net(w_query, w_map)

    def estimate_yaw(self, w_query: torch.Tensor, w_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return yaw_from_output(self.yaw_output(w_query, w_map))

    def yaw_loss(self, w_query: torch.Tensor, w_map: torch.Tensor, delta_deg: torch.Tensor) -> torch.Tensor:
        return orientation_loss(self.yaw_output(w_query, w_map), delta_deg)

    def fuse_for_inference(self, channels_last: bool = True) -> OreosNet:
        """Switch to eval mode, fold batch norms into the convolutions, use channels_last.

        In place; returns ``self``. A fused model cannot be trained further or
        saved with :func:`oreos.models.weights.save_weights` (its keys differ).
        """
        self.eval()
        for block in self.blocks:
            block.fuse()
        self.use_channels_last(channels_last)
        self.fused = True
        return self

    def fused_copy(self, channels_last: bool = True) -> OreosNet:
        """A fused copy for inference; ``self`` stays trainable."""
        return copy.deepcopy(self).fuse_for_inference(channels_last)
