"""PNG strips of frames, like the paper's figures: rows of frames, upscaled for reading."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from ktrl.io import atomic_path


def frames_grid(rows: list[np.ndarray], gap: int = 2) -> np.ndarray:
    """rows of (K,H,W) uint8 frames -> one (R*H + gaps, K*W + gaps) uint8 image, white gaps."""
    k, h, w = rows[0].shape
    out = np.full((len(rows) * (h + gap) - gap, k * (w + gap) - gap), 255, np.uint8)
    for r, frames in enumerate(rows):
        for c, frame in enumerate(frames):
            out[r * (h + gap): r * (h + gap) + h, c * (w + gap): c * (w + gap) + w] = frame
    return out


def save_png(path: str | Path, image: np.ndarray, scale: int = 3) -> None:
    """Save a (H,W) grey or (H,W,3) RGB uint8 image, each pixel a scale x scale block, atomically."""
    img = Image.fromarray(np.ascontiguousarray(image)).resize(
        (image.shape[1] * scale, image.shape[0] * scale), Image.NEAREST)
    with atomic_path(path) as tmp:
        img.save(tmp, format="PNG")
