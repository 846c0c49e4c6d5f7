"""The visual variants of Breakout of Gamrian & Goldberg (ICML 2019, "Transfer Learning for Related
RL Tasks via Image-to-Image Translation"): distractors drawn on the screen, which no rotation,
affine or grey-level map removes.

Their agent crops rows 34 to 194 of the 210x160 RGB screen, resizes that to 80x80 and draws there
(row, column of the 80x80 frame; RGB):

    constant_rectangle  a 2x4 block, rows 60-61, columns 60-63, (0, 191, 255), fixed
    moving_square       a 3x3 block, rows 60-62, its left column 20, then 40, then 60, then 20 again,
                        (255, 0, 0), moving on every 1,000 agent steps (game ends do not reset it)
    green_lines         six 1-pixel lines at rows 32, 40, ..., 72 from column 4, of lengths 45, 37,
                        29, 21, 13 and 5, (102, 203, 50)

Here each is drawn at the same place on the screen: 80x80 pixel (r, c) is the 2x2 block of screen
rows 34 + 2r, 35 + 2r and columns 2c, 2c + 1. The environment's 84x84 grey frame averages areas of
the 210x160 screen, so an 84x84 pixel takes the block's grey level in the share of its area that
the block covers there: exactly the block's grey where it covers all of it, the pixel's own value
where it covers none, in between at the block's edges (as if the block's edge pixel were of one
grey level underneath). The grey level is ALE's: round(0.299 R + 0.587 G + 0.114 B).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

SCREEN = (210, 160)  # ALE's screen, rows x columns
CROP_TOP = 34  # the first screen row of the peers' 80x80 frame
CELL = 2  # screen pixels per 80x80 pixel, on each axis ((194 - 34) / 80 and 160 / 80)
MOVE_EVERY = 1000  # agent steps between the moving square's places
SQUARE_COLUMNS = (20, 40, 60)


class Block(NamedTuple):
    """A rectangle of the peers' 80x80 frame: rows [top, bottom), columns [left, right)."""

    top: int
    bottom: int
    left: int
    right: int
    rgb: tuple[int, int, int]


CONSTANT_RECTANGLE = (Block(60, 62, 60, 64, (0, 191, 255)),)
GREEN_LINES = tuple(Block(row, row + 1, 4, 4 + length, (102, 203, 50))
                    for row, length in zip(range(32, 80, 8), (45, 37, 29, 21, 13, 5), strict=True))


def moving_square(place: int) -> tuple[Block, ...]:
    """The moving square at its `place`-th position (0, 1, 2, 0, ...)."""
    left = SQUARE_COLUMNS[place % len(SQUARE_COLUMNS)]
    return (Block(60, 63, left, left + 3, (255, 0, 0)),)


def grey(rgb: tuple[int, int, int]) -> int:
    """ALE's grey level of an RGB colour (its grayscale screen, checked against its palette)."""
    r, g, b = rgb
    return int(np.floor(0.299 * r + 0.587 * g + 0.114 * b + 0.5))


@functools.cache
def _area_weights(out: int, size: int) -> np.ndarray:
    """(out, size): the share of output pixel i's span that screen pixel j covers (an area resize)."""
    edges = np.arange(out + 1) * size / out
    lo, hi = edges[:-1, None], edges[1:, None]
    j = np.arange(size)[None, :]
    return np.clip(np.minimum(hi, j + 1) - np.maximum(lo, j), 0.0, None) * out / size


@functools.cache
def coverage(block: Block, height: int = 84, width: int = 84) -> np.ndarray:
    """(height, width) float: the share of each frame pixel's area that `block` covers on the screen."""
    rows = np.zeros(SCREEN[0])
    rows[CROP_TOP + CELL * block.top:CROP_TOP + CELL * block.bottom] = 1.0
    cols = np.zeros(SCREEN[1])
    cols[CELL * block.left:CELL * block.right] = 1.0
    return np.outer(_area_weights(height, SCREEN[0]) @ rows, _area_weights(width, SCREEN[1]) @ cols)


def draw(frames: np.ndarray, blocks: tuple[Block, ...]) -> np.ndarray:
    """(..., H, W) uint8 frames with the blocks drawn on each, rounded to the nearest grey level."""
    out = frames.astype(np.float64)
    h, w = frames.shape[-2:]
    for block in blocks:
        cov = coverage(block, h, w)
        out = out * (1.0 - cov) + grey(block.rgb) * cov
    return np.floor(out + 0.5).astype(np.uint8)


def draw_variant(stacks: np.ndarray, name: str, step: int) -> np.ndarray:
    """(..., 4, H, W) frame stacks of agent step `step` (the newest frame's) with variant `name`
    drawn: the moving square's place is that of the step at which each frame of the stack was seen."""
    if name == "constant_rectangle":
        return draw(stacks, CONSTANT_RECTANGLE)
    if name == "green_lines":
        return draw(stacks, GREEN_LINES)
    out = np.empty_like(stacks)
    depth = stacks.shape[-3]
    for k in range(depth):  # frame k of the stack was seen depth - 1 - k steps before the newest
        seen = max(0, step - (depth - 1 - k))
        out[..., k, :, :] = draw(stacks[..., k, :, :], moving_square(seen // MOVE_EVERY))
    return out


VARIANTS = ("constant_rectangle", "moving_square", "green_lines")
