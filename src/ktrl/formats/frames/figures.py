"""Pictures of frames: what a generator makes of target frames."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ktrl.images import frames_grid


def frames_strip(g_t: nn.Module, frames_t: torch.Tensor) -> np.ndarray:
    """Target frames (top row) above their mapped frames G_T(s) (bottom row), newest frame of
    each stack, as one uint8 image."""
    was_training = g_t.training
    g_t.eval()
    with torch.no_grad():
        mapped = g_t(frames_t)
    g_t.train(was_training)

    def row(x: torch.Tensor) -> np.ndarray:
        return (x[:, -1].float().clamp(0, 1) * 255).round().byte().cpu().numpy()

    return frames_grid([row(frames_t), row(mapped)])
