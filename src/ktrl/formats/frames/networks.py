"""The Q-network of frames. Frames enter as uint8 in [0, 255] or as float32 in [0, 1]: the one value
range used end to end is [0, 1] floats, so that anything upstream (a generator) can feed it directly."""

from __future__ import annotations

import torch
from torch import nn

from ktrl.unit_range import to_unit


class QNetwork(nn.Module):
    """The Nature-DQN CNN, optionally narrower and with LayerNorm.

    (B,4,84,84) uint8 in [0,255] or float32 in [0,1] -> (B,A) float32 Q-values.
    Differentiable in a float input, so that a correspondence can be learned through it.
    """

    def __init__(self, n_actions: int, width: float = 1.0, layer_norm: bool = False,
                 in_channels: int = 4):
        super().__init__()
        self.arch = {"n_actions": n_actions, "width": width, "layer_norm": layer_norm,
                     "in_channels": in_channels}
        c1, c2, c3, h = (max(1, round(c * width)) for c in (32, 64, 64, 512))

        def norm(c: int) -> nn.Module:
            # GroupNorm with one group is LayerNorm over (C,H,W) of a feature map.
            return nn.GroupNorm(1, c) if layer_norm else nn.Identity()

        self.features = nn.Sequential(
            nn.Conv2d(in_channels, c1, 8, stride=4), norm(c1), nn.ReLU(),
            nn.Conv2d(c1, c2, 4, stride=2), norm(c2), nn.ReLU(),
            nn.Conv2d(c2, c3, 3, stride=1), norm(c3), nn.ReLU(),
            nn.Flatten(),
            nn.Linear(c3 * 7 * 7, h), nn.LayerNorm(h) if layer_norm else nn.Identity(), nn.ReLU(),
        )
        self.head = nn.Linear(h, n_actions)

    def body_and_head(self) -> tuple[nn.Sequential, nn.Module]:
        """Everything before the last linear layer, and that layer."""
        return self.features, self.head

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(to_unit(obs))).float()
