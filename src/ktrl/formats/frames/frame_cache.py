"""G_T in play, each frame mapped once.

In play, the stack at step t+1 holds three of the frames of the stack at step t, shifted by one.
A generator that maps every frame alike and alone (`single_frame_map`) then gives the same three
mapped frames again: `FrameCache` keeps them and maps only the newest frame of a stack that is the
previous one shifted, and every frame of any other (the first stack of a game, after a reset).
The result is G_T(stack) as G_T computes it, a quarter of the work.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from ktrl.unit_range import to_unit


def single_frame_map(g: torch.nn.Module) -> Callable[[torch.Tensor], torch.Tensor] | None:
    """The map of one frame, (N,1,H,W) -> (N,1,H,W), of a generator that maps every frame of a
    stack alike and alone (its `frame_map`: the frame-wise ResNet, the structured layers and chains
    of those), so that G(stack) is the stack of that map's frames; None for a generator that mixes
    the frames."""
    frame_map = getattr(g, "frame_map", None)
    return frame_map() if frame_map is not None else None


class FrameCache:
    """obs (N,C,H,W) uint8 stacks, one call per step of N environments -> G_T(obs) (N,C,H,W)."""

    def __init__(self, frame_map: Callable[[torch.Tensor], torch.Tensor], device: torch.device):
        self.frame_map, self.device = frame_map, device
        self.obs: np.ndarray | None = None
        self.out: torch.Tensor | None = None
        self.frames_mapped = 0  # frames through the generator so far

    def __call__(self, obs: np.ndarray) -> torch.Tensor:
        n, c, h, w = obs.shape
        if self.obs is None or self.obs.shape != obs.shape:
            shifted = np.zeros(n, bool)
        else:
            shifted = (obs[:, :-1] == self.obs[:, 1:]).reshape(n, -1).all(1)
        k = int(shifted.sum())
        frames = np.concatenate([obs[shifted, -1:], obs[~shifted].reshape(-1, 1, h, w)])
        mapped = self.frame_map(to_unit(torch.from_numpy(frames).to(self.device)))
        self.frames_mapped += len(frames)
        out = torch.empty((n, c, h, w), dtype=mapped.dtype, device=mapped.device)
        keep = torch.from_numpy(shifted).to(mapped.device)
        if k:
            out[keep] = torch.cat([self.out[keep][:, 1:].to(mapped.dtype), mapped[:k]], 1)
        if k < n:
            out[~keep] = mapped[k:].reshape(n - k, c, h, w)
        self.obs, self.out = obs.copy(), out
        return out
