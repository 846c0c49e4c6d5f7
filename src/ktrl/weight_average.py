"""An exponential moving average of a network's weights (Polyak averaging): a GAN generator's
weights swing from update to update, and the average of its recent ones is the steadier map
(Yazici et al., "The Unusual Effectiveness of Averaging in GAN Training", ICLR 2019)."""

from __future__ import annotations

import copy

import torch
from torch import nn


def average_start(net: nn.Module) -> dict[str, torch.Tensor]:
    """The average of `net`'s weights so far, as it starts: a copy of its state."""
    return {k: v.detach().clone() for k, v in net.state_dict().items()}


def average_step(average: dict[str, torch.Tensor], net: nn.Module, decay: float) -> None:
    """average <- decay * average + (1 - decay) * net's weights, in place; a state entry that is
    not a float (a counter) is copied."""
    with torch.no_grad():
        for k, v in net.state_dict().items():
            if v.is_floating_point():
                average[k].lerp_(v, 1.0 - decay)
            else:
                average[k].copy_(v)


def with_weights(net: nn.Module, weights: dict[str, torch.Tensor]) -> nn.Module:
    """A copy of `net` holding `weights`, in `net`'s train or eval mode; `net` is left as it is."""
    out = copy.deepcopy(net)
    out.load_state_dict(weights)
    return out
