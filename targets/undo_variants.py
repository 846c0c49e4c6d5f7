"""The best that a map of one frame at a time can do to undo a Breakout variant, as target transforms
defined outside `ktrl`: a ceiling for the frame-wise G_Ts of docs/targets.md.

    python -m ktrl.zero_shot --preset breakout-green-lines --q-source Q \\
        --transforms green_lines,green_lines+targets.undo_variants:green_lines

Each function knows exactly where and in what grey level the variant drew its blocks (nothing a
G_T is told). Where a block covered part of a pixel, the pixel's own grey level is worked out again
from the drawn one; where it covered all of it, what lay underneath (the ball, now and then) is
gone from that frame, and the pixel is given the black of Breakout's background there. A G_T that
sees one frame can do no better; one that sees the stack could, from the frames before.
"""

import numpy as np

from ktrl.formats.frames import variants
from ktrl.formats.frames.variants import CONSTANT_RECTANGLE, GREEN_LINES, SQUARE_COLUMNS, Block, grey

FULL = 1.0 - 1e-9  # a share of a pixel's area this large is all of it (the areas are sums of floats)


def coverage(block: Block, height: int, width: int) -> np.ndarray:
    """The share of each pixel that `block` covers, 1 where it covers all of it."""
    cov = variants.coverage(block, height, width)
    return np.where(cov >= FULL, 1.0, cov)


def undraw(frames: np.ndarray, blocks: tuple[Block, ...]) -> np.ndarray:
    """(..., H, W) uint8 frames with `blocks` (drawn by variants.draw, none overlapping) undone
    where they covered part of a pixel, and black where they covered all of it."""
    out = frames.astype(np.float64)
    h, w = frames.shape[-2:]
    for block in blocks:
        cov = coverage(block, h, w)
        part = (cov > 0) & (cov < 1)
        under = (out - grey(block.rgb) * cov) / np.where(part, 1.0 - cov, 1.0)
        out = np.where(part, under, out)
        out = np.where(cov >= 1, 0.0, out)
    return np.clip(np.floor(out + 0.5), 0, 255).astype(np.uint8)


def _square_place(frame: np.ndarray) -> int | None:
    """Which of the moving square's places is drawn on one (H, W) frame: the one whose wholly
    covered pixels all have the square's grey level; None where none has."""
    for place in range(len(SQUARE_COLUMNS)):
        (block,) = variants.moving_square(place)
        full = coverage(block, *frame.shape) >= 1
        if (frame[full] == grey(block.rgb)).all():
            return place
    return None


def constant_rectangle(stack: np.ndarray) -> np.ndarray:
    """(4, 84, 84) uint8 of the constant-rectangle variant -> the rectangle undone."""
    return undraw(stack, CONSTANT_RECTANGLE)


def green_lines(stack: np.ndarray) -> np.ndarray:
    """(4, 84, 84) uint8 of the green-lines variant -> the lines undone."""
    return undraw(stack, GREEN_LINES)


def moving_square(stack: np.ndarray) -> np.ndarray:
    """(4, 84, 84) uint8 of the moving-square variant -> the square undone at the place each frame
    shows it (a stack seen as the square moves on has it at two places)."""
    out = stack.copy()
    for k, frame in enumerate(stack):
        place = _square_place(frame)
        if place is not None:
            out[k] = undraw(frame, variants.moving_square(place))
    return out
