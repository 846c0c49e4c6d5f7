"""The image pool of CycleGAN (Shrivastava et al. 2017): the discriminator sees a mix of the newest
generated images and older ones, which damps oscillation between generator and discriminator."""

from __future__ import annotations

import numpy as np
import torch


class ImagePool:
    """Keeps up to `size` past fakes; `query` returns a batch of the same shape as its input."""

    def __init__(self, size: int, rng: np.random.Generator):
        self.size = size
        self.rng = rng
        self.images: list[torch.Tensor] = []

    def query(self, fakes: torch.Tensor) -> torch.Tensor:
        """Each image goes into the pool; half the time an older one is handed back instead."""
        if self.size == 0:
            return fakes
        out = []
        for img in fakes.detach():
            if len(self.images) < self.size:
                self.images.append(img.clone())
                out.append(img)
            elif self.rng.random() < 0.5:
                i = int(self.rng.integers(0, self.size))
                out.append(self.images[i])
                self.images[i] = img.clone()
            else:
                out.append(img)
        return torch.stack(out)
