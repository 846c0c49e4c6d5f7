"""The target transforms of frames: exact, deterministic maps of uint8 frame stacks.

Convention: a transform acts on the last two axes (height, width) of an array, alike on every
frame of a stack, and keeps the frame order. Coordinates are (row, column), row 0 at the top.

Geometric (the dihedral group of the square, then two that lose the border):
    identity
    rot90          numpy's np.rot90(x, 1, axes=(-2, -1)): a quarter turn counter-clockwise as shown
    rot180, rot270 two and three such turns (rot270: the clockwise quarter turn)
    hflip          mirror left-right;  vflip: mirror top-bottom
    transpose      swap the two image axes: out[i, j] = x[j, i] (a mirror in the main diagonal)
    antitranspose  the mirror in the other diagonal: out[i, j] = x[W-1-j, H-1-i]
    zoom           crop the centre (round(H / target.zoom) x round(W / target.zoom)), resize it back to
                   H x W bilinearly (pixel centres aligned), round to the nearest grey level (halves up)
    shift          move the picture target.shift = [dx, dy] pixels right and down (negative: left,
                   up); what comes in from outside is the frame's background, its most frequent value
Appearance:
    invert         255 - x
    gamma          255 (x / 255) ** target.gamma, rounded to the nearest grey level
Distractors (the visual variants of Breakout of Gamrian & Goldberg, `variants.py`):
    constant_rectangle, moving_square, green_lines
Defined outside the project:
    package.module:function   a pure function from one uint8 frame stack (4, H, W) to one of the
                              same shape and dtype (`ktrl.imports`: `targets.example:swap_paddles`)
A composition is written `a+b` (for example `rot90+invert`) and applied left to right.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from ktrl.errors import KtError
from ktrl.formats.frames.variants import VARIANTS, draw_variant
from ktrl.imports import is_import_path, load_function

DIHEDRAL = ("identity", "rot90", "rot180", "rot270", "hflip", "vflip", "transpose", "antitranspose")
TRANSFORMS = (*DIHEDRAL, "zoom", "shift", "invert", "gamma", *VARIANTS)  # the named parts
_INVERSE = {"identity": "identity", "rot90": "rot270", "rot180": "rot180", "rot270": "rot90",
            "hflip": "hflip", "vflip": "vflip", "transpose": "transpose",
            "antitranspose": "antitranspose", "invert": "invert"}
# Each dihedral part as the 2x2 matrix that takes an output pixel's centred (row, column) to the
# input pixel it shows: out[p] = x[M p] (square frames).
DIHEDRAL_MATRIX = {
    "identity": ((1, 0), (0, 1)), "rot90": ((0, 1), (-1, 0)), "rot180": ((-1, 0), (0, -1)),
    "rot270": ((0, -1), (1, 0)), "hflip": ((1, 0), (0, -1)), "vflip": ((-1, 0), (0, 1)),
    "transpose": ((0, 1), (1, 0)), "antitranspose": ((0, -1), (-1, 0)),
}


def unknown_part(spec: str) -> str | None:
    """The first part of `spec` that is neither a transform nor an import path, or None."""
    return next((p for p in (q.strip() for q in spec.split("+"))
                 if p not in TRANSFORMS and not is_import_path(p)), None)


def split_transform(spec: str) -> tuple[str, ...]:
    """The parts of `spec` ('rot90+invert' -> ('rot90', 'invert')); a one-line error names any part
    that is not a transform."""
    bad = unknown_part(spec)
    if bad is not None:
        raise KtError(f"target.transform: unknown part {bad!r} in {spec!r} "
                      f"(known: {', '.join(TRANSFORMS)}, or package.module:function; compose with +)")
    return tuple(p.strip() for p in spec.split("+"))


@dataclasses.dataclass(frozen=True)
class FrameTransform:
    """A transform spec and the parameters its parts use."""

    spec: str = "identity"
    zoom: float = 1.0
    shift: tuple[int, int] = (0, 0)
    gamma: float = 1.0

    def __post_init__(self) -> None:
        for part in split_transform(self.spec):
            if is_import_path(part):
                load_function(part, "target.transform")

    @classmethod
    def of(cls, target: Any) -> FrameTransform:
        """From a TargetConfig (or anything with its attributes)."""
        return cls(target.transform, float(target.zoom), (int(target.shift[0]), int(target.shift[1])),
                   float(target.gamma))

    @functools.cached_property
    def parts(self) -> tuple[str, ...]:
        """Parsed once: a transform is applied at every environment step."""
        return split_transform(self.spec)

    def params(self) -> dict[str, Any]:
        """The parameters of the parts it has, as a memory records them."""
        used = set(self.parts)
        out: dict[str, Any] = {}
        if "zoom" in used:
            out["zoom"] = self.zoom
        if "shift" in used:
            out["shift"] = list(self.shift)
        if "gamma" in used:
            out["gamma"] = self.gamma
        return out

    @functools.cached_property
    def functions(self) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
        """The parts named by import path, loaded."""
        return {p: load_function(p, "target.transform") for p in self.parts if is_import_path(p)}

    def __call__(self, frames: np.ndarray, step: int = 0) -> np.ndarray:
        """(..., H, W) uint8 -> (..., H', W') uint8, contiguous; quarter turns swap H and W.
        `step` is the agent step of the newest frame (the moving square moves with it); a
        variant or a function defined outside takes stacks (..., 4, H, W)."""
        out = frames
        for part in self.parts:
            if part in VARIANTS:
                out = draw_variant(out, part, step)
            elif part in self.functions:
                out = _apply_function(out, part, self.functions[part])
            else:
                out = _apply_part(out, part, self)
        return np.ascontiguousarray(out)

    def dihedral_matrix(self) -> np.ndarray | None:
        """The 2x2 matrix of the geometric part (out[p] = x[M p] about the centre), when all of it
        is dihedral; None when it has a zoom or a shift."""
        m = np.eye(2, dtype=int)
        for part in self.parts:
            if part in ("zoom", "shift") or is_import_path(part):
                return None
            if part in DIHEDRAL_MATRIX:
                m = m @ np.array(DIHEDRAL_MATRIX[part])
        return m

    def intensity_curve(self, levels: np.ndarray) -> np.ndarray:
        """What the appearance parts make of each grey level in `levels` (uint8)."""
        out = levels.astype(np.uint8)
        for part in self.parts:
            if part in ("invert", "gamma"):
                out = _apply_part(out, part, self)
        return out


def _apply_function(x: np.ndarray, path: str, fn: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """`fn` applied to each stack of x (..., 4, H, W); a one-line error where it changes the
    shape or the dtype of a stack."""
    stacks = x.reshape(-1, *x.shape[-3:])
    out = np.empty_like(stacks)
    for i, stack in enumerate(stacks):
        y = np.asarray(fn(stack.copy()))
        if y.shape != stack.shape or y.dtype != stack.dtype:
            raise KtError(f"target.transform: {path} maps a {stack.shape} {stack.dtype} stack to "
                          f"{y.shape} {y.dtype}; it must keep the shape and the dtype")
        out[i] = y
    return out.reshape(x.shape)


def _apply_part(x: np.ndarray, part: str, t: FrameTransform) -> np.ndarray:
    if part == "identity":
        return x
    if part in ("rot90", "rot180", "rot270"):
        return np.rot90(x, {"rot90": 1, "rot180": 2, "rot270": 3}[part], axes=(-2, -1))
    if part == "hflip":
        return x[..., :, ::-1]
    if part == "vflip":
        return x[..., ::-1, :]
    if part == "transpose":
        return np.swapaxes(x, -1, -2)
    if part == "antitranspose":
        return np.swapaxes(x, -1, -2)[..., ::-1, ::-1]
    if part == "invert":
        return 255 - x
    if part == "gamma":
        return _gamma_table(t.gamma)[x]
    if part == "zoom":
        return zoom_frames(x, t.zoom)
    return shift_frames(x, *t.shift)


@functools.cache
def _gamma_table(gamma: float) -> np.ndarray:
    levels = np.arange(256, dtype=np.float64) / 255.0
    return np.round(255.0 * levels ** gamma).astype(np.uint8)


@functools.cache
def _resize_matrix(size: int, crop: int) -> np.ndarray:
    """(size, size) weights that take the centred `crop` pixels of a line of `size` to `size`
    pixels by linear interpolation, pixel centres aligned."""
    start = (size - crop) / 2.0
    pos = start + (np.arange(size) + 0.5) * crop / size - 0.5  # input coordinate of each output pixel
    pos = np.clip(pos, 0.0, size - 1.0)
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, size - 1)
    w = pos - lo
    m = np.zeros((size, size))
    m[np.arange(size), lo] += 1.0 - w
    m[np.arange(size), hi] += w
    return m


def zoom_frames(x: np.ndarray, zoom: float) -> np.ndarray:
    """The centre of every frame, 1/zoom of each side, enlarged back to the frame's size."""
    h, w = x.shape[-2:]
    rows = _resize_matrix(h, max(1, round(h / zoom)))
    cols = _resize_matrix(w, max(1, round(w / zoom)))
    out = np.matmul(np.matmul(rows, x.astype(np.float64)), cols.T)  # two products: 2 x 84^3 a frame
    # Halves rounded up, whatever the last bit of the sums (bilinear weights of 1/2 make exact halves).
    return np.clip(np.floor(out + 0.5 + 1e-9), 0, 255).astype(np.uint8)


def background(x: np.ndarray) -> np.ndarray:
    """The most frequent grey level of every frame, shaped to broadcast against it."""
    flat = x.reshape(-1, x.shape[-2] * x.shape[-1])
    counts = np.zeros((flat.shape[0], 256), np.int64)
    np.add.at(counts, (np.arange(flat.shape[0])[:, None], flat), 1)
    return counts.argmax(1).astype(x.dtype).reshape(*x.shape[:-2], 1, 1)


def shift_frames(x: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """Every frame moved dx pixels right and dy down, the uncovered edge filled with its background."""
    h, w = x.shape[-2:]
    out = np.broadcast_to(background(x), x.shape).copy()
    src_r, dst_r = slice(max(0, -dy), min(h, h - dy)), slice(max(0, dy), min(h, h + dy))
    src_c, dst_c = slice(max(0, -dx), min(w, w - dx)), slice(max(0, dx), min(w, w + dx))
    out[..., dst_r, dst_c] = x[..., src_r, src_c]
    return out


def apply_transform(frames: np.ndarray, spec: str, **params: Any) -> np.ndarray:
    """`FrameTransform(spec, **params)(frames)`."""
    return FrameTransform(spec, **params)(frames)


def inverse_transform(spec: str) -> str:
    """The transform that undoes `spec` exactly; zoom, shift and gamma have none (they lose the
    border or merge grey levels)."""
    inverse = []
    for part in reversed(split_transform(spec)):
        if part not in _INVERSE:
            raise KtError(f"target.transform: {part!r} in {spec!r} has no exact inverse")
        inverse.append(_INVERSE[part])
    return "+".join(inverse)


def geometric_inverse(t: FrameTransform, height: int = 84, width: int = 84) -> np.ndarray:
    """The 2x3 matrix, in affine_grid's convention (an output pixel's (x, y), the frame spanning
    [-1, 1], read at theta (x, y, 1)), of the map that undoes the geometric parts of `t`: what an
    affine G_T would be if it undid them exactly. (zoom and shift lose the border: the matrix
    still says where every pixel inside the frame comes from.)"""
    swap = np.array([[0, 1], [1, 0]])
    forward = np.eye(3)  # target(p) = source(forward p), composed part by part
    for part in t.parts:
        step = np.eye(3)
        if part in DIHEDRAL_MATRIX:
            step[:2, :2] = swap @ np.array(DIHEDRAL_MATRIX[part]) @ swap
        elif part == "zoom":
            step[0, 0] = round(width / t.zoom) / width
            step[1, 1] = round(height / t.zoom) / height
        elif part == "shift":
            step[:2, 2] = [-2.0 * t.shift[0] / width, -2.0 * t.shift[1] / height]
        forward = forward @ step
    return np.linalg.inv(forward)[:2]


def intensity_inverse(t: FrameTransform, levels: np.ndarray) -> np.ndarray:
    """For each grey level of a target frame, the mean source level that the appearance parts of
    `t` take to it (NaN where none does): what an intensity G_T would be if it undid them."""
    source = np.arange(256)
    image = t.intensity_curve(source.astype(np.uint8)).astype(int)
    out = np.full(len(levels), np.nan)
    for i, level in enumerate(levels):
        hits = source[image == int(level)]
        if len(hits):
            out[i] = hits.mean()
    return out
