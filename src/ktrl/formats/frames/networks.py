"""The Q-network of frames. Frames enter as uint8 in [0, 255] or as float32 in [0, 1]: the one value
range used end to end is [0, 1] floats, so that anything upstream (a generator) can feed it directly."""

from __future__ import annotations

import torch
from torch import nn

from ktrl.unit_range import to_unit


class ChannelLayerNorm(nn.Module):
    """LayerNorm over the channels at each position of a (B,C,H,W) feature map: what a LayerNorm on
    the last axis of an NHWC map does (the reference PQN's convolutions)."""

    def __init__(self, channels: int):
        super().__init__()
        self.norm = nn.LayerNorm(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # A channels-last map permutes to a contiguous NHWC view: no copy in that layout.
        return self.norm(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


def he_init(net: nn.Module) -> None:
    """He-normal weights (fan in, ReLU gain) in every hidden layer, LeCun-normal in the last linear
    layer, zero biases: the reference PQN's initialisation, in place of torch's default."""
    layers = [m for m in net.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    for m in layers:
        nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu" if m is not layers[-1]
                                else "linear")
        nn.init.zeros_(m.bias)


class QNetwork(nn.Module):
    """The Nature-DQN CNN, optionally narrower and with LayerNorm.

    (B,4,84,84) uint8 in [0,255] or float32 in [0,1] -> (B,A) float32 Q-values.
    Differentiable in a float input, so that a correspondence can be learned through it.
    `norm` says what LayerNorm normalises a convolution's output over: "map", its channels and
    positions together, or "channels", the channels at each position. `init`: "torch" (the layers'
    defaults) or "he" (`he_init`); it only draws the first weights, so a saved file does not keep it.
    """

    def __init__(self, n_actions: int, width: float = 1.0, layer_norm: bool = False,
                 in_channels: int = 4, norm: str = "map", init: str = "torch"):
        super().__init__()
        if norm not in ("map", "channels") or init not in ("torch", "he"):
            raise ValueError(f"QNetwork: norm must be map or channels and init torch or he, got "
                             f"{norm!r}, {init!r}")
        self.arch = {"n_actions": n_actions, "width": width, "layer_norm": layer_norm,
                     "in_channels": in_channels, "norm": norm}
        c1, c2, c3, h = (max(1, round(c * width)) for c in (32, 64, 64, 512))

        def norm_layer(c: int) -> nn.Module:
            if not layer_norm:
                return nn.Identity()
            # GroupNorm with one group is LayerNorm over (C,H,W) of a feature map.
            return nn.GroupNorm(1, c) if norm == "map" else ChannelLayerNorm(c)

        self.features = nn.Sequential(
            nn.Conv2d(in_channels, c1, 8, stride=4), norm_layer(c1), nn.ReLU(),
            nn.Conv2d(c1, c2, 4, stride=2), norm_layer(c2), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=1), norm_layer(c3), nn.ReLU(),
            nn.Flatten(),
            nn.Linear(c3 * 7 * 7, h), nn.LayerNorm(h) if layer_norm else nn.Identity(), nn.ReLU(),
        )
        self.head = nn.Linear(h, n_actions)
        if init == "he":
            he_init(self)

    def body_and_head(self) -> tuple[nn.Sequential, nn.Module]:
        """Everything before the last linear layer, and that layer."""
        return self.features, self.head

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(to_unit(obs))).float()
