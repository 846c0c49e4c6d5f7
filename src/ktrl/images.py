"""PNG strips of frames, like the paper's figures: rows of frames, upscaled for reading."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from ktrl.io import atomic_path


def frames_grid(rows: list[np.ndarray], gap: int = 2) -> np.ndarray:
    """rows of (K,H,W) uint8 frames -> one (R*H + gaps, K*W + gaps) uint8 image, white gaps."""
    k, h, w = rows[0].shape
    out = np.full((len(rows) * (h + gap) - gap, k * (w + gap) - gap), 255, np.uint8)
    for r, frames in enumerate(rows):
        for c, frame in enumerate(frames):
            out[r * (h + gap): r * (h + gap) + h, c * (w + gap): c * (w + gap) + w] = frame
    return out


LINE = 14  # pixels of one line of the default font, with its spacing


def labelled(image: np.ndarray, scale: int = 3, title: str = "", rows: Sequence[str] = ()) -> Image.Image:
    """A (H,W) grey or (H,W,3) RGB uint8 image, each pixel a scale x scale block, with `title`
    in a band above it and the name of each of its equal-height rows in a margin to its left."""
    img = Image.fromarray(np.ascontiguousarray(image)).resize(
        (image.shape[1] * scale, image.shape[0] * scale), Image.NEAREST).convert("RGB")
    if not title and not rows:
        return img
    draw = ImageDraw.Draw(img)
    margin = (max(int(draw.textlength(r)) for r in rows) + 8) if rows else 0
    band = LINE + 6 if title else 0
    width = max(img.width + margin, int(draw.textlength(title)) + margin + 6 if title else 0)
    out = Image.new("RGB", (width, img.height + band), "white")
    out.paste(img, (margin, band))
    draw = ImageDraw.Draw(out)
    if title:
        draw.text((margin + 2, 3), title, fill="black")
    for r, name in enumerate(rows):
        centre = band + (r + 0.5) * img.height / len(rows)
        draw.text((2, centre - LINE / 2), name, fill="black")
    return out


def save_png(path: str | Path, image: np.ndarray, scale: int = 3, title: str = "",
             rows: Sequence[str] = ()) -> None:
    """Save `labelled(image, scale, title, rows)` as a PNG, atomically (a plain grey image without
    labels stays one channel)."""
    img = (labelled(image, scale, title, rows) if title or rows else
           Image.fromarray(np.ascontiguousarray(image)).resize(
               (image.shape[1] * scale, image.shape[0] * scale), Image.NEAREST))
    with atomic_path(path) as tmp:
        img.save(tmp, format="PNG")
