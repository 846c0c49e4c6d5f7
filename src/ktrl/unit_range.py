"""The one value range used end to end: states enter networks as float32, frames in [0, 1]."""

from __future__ import annotations

import torch


def to_unit(obs: torch.Tensor) -> torch.Tensor:
    """uint8 frames in [0,255] -> float32 in [0,1]; float states pass unchanged."""
    if obs.dtype == torch.uint8:
        return obs.float().div_(255.0)
    return obs
