"""Structured frame generators: a few parameters, each map exactly invertible, started from a search.

    RotationGenerator   one angle about the frame's centre
    AffineGenerator     a full 2x3 matrix (any rotation, reflection, scale, shear and shift)
    IntensityGenerator  one map of grey levels, shared by every pixel and frame

Each maps every frame of a stack alike and alone, takes and gives float32 in [0, 1], and is a
`SearchedLayer`: the correspondence learner starts it at the best of a few candidates scored on
the data (the losses are not convex in these parameters; a reflection cannot be reached from the
identity by gradient steps), then refines it by gradient with `correspondence.rotation_lr`.
Nothing in a layer is set from the target transform: every one starts at the identity.

Spatial layers sample bilinearly while training, so that gradients reach their parameters through
the image. In eval mode (when the policy plays) a map within a small tolerance of an exact pixel
map (a dihedral element with a whole-pixel shift) samples the nearest pixel, which gives the exact
turned, mirrored or shifted frame: bilinear sampling a quarter of a degree off blurs the 2-pixel
ball, and Q_S then lost whole games (docs/correspondence.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from ktrl.formats.base import SearchedLayer

# The affine search's candidates (in the units of affine_grid: the frame spans [-1, 1]).
# Each list starts at the identity: where every candidate scores the same, the first is kept.
AFFINE_SCALES = (1.0, 0.8, 0.9, 1.1, 1.2, 1.3)  # > 1 shows a wider area: the picture shrinks
AFFINE_SHIFT = tuple(sorted(range(-12, 13), key=abs))  # whole pixels, each axis: 0, -1, 1, ...
AFFINE_FINE_SHIFT = (0, -1, 1, -2, 2)  # pixels about the best of those
# The 2x2 matrices of the dihedral group in affine_grid's (x, y) = (column, row) coordinates.
DIHEDRAL_XY = (((1, 0), (0, 1)), ((0, -1), (1, 0)), ((-1, 0), (0, -1)), ((0, 1), (-1, 0)),
               ((-1, 0), (0, 1)), ((1, 0), (0, -1)), ((0, 1), (1, 0)), ((0, -1), (-1, 0)))
INTENSITY_GAMMAS = (1.0, 1 / 3, 1 / 2, 2 / 3, 1.5, 2.0, 3.0)  # curves x**g and 1 - x**g
PIXEL_TOLERANCE = 0.4  # pixels: a map this close to an exact pixel map samples the nearest pixel


def _sample(x: torch.Tensor, theta: torch.Tensor, mode: str, padding: str) -> torch.Tensor:
    # In fp32 whatever the autocast: affine_grid's matrix product would round the sampling grid to
    # bf16, about 0.16 pixels at the frame's edge.
    with torch.autocast(x.device.type, enabled=False):
        x = x.float()
        grid = F.affine_grid(theta.float().expand(x.shape[0], 2, 3), list(x.shape), align_corners=False)
        return F.grid_sample(x, grid, mode=mode, padding_mode=padding, align_corners=False)


class RotationGenerator(SearchedLayer, nn.Module):
    """Rotates every frame of a stack by one learnable angle about the frame's centre.

    The angle starts at `init_degrees` (0 by default: the identity, no knowledge of the target);
    the area rotated in from outside the frame is black. Within about a quarter degree of a quarter
    turn, nearest sampling gives the exact turned frame.
    """

    def __init__(self, init_degrees: float = 0.0):
        super().__init__()
        self.angle = nn.Parameter(torch.tensor(math.radians(init_degrees)))

    @property
    def degrees(self) -> float:
        """The angle in (-180, 180]."""
        d = math.degrees(float(self.angle.detach())) % 360.0
        return d - 360.0 if d > 180.0 else d

    @property
    def searched(self) -> nn.Parameter:
        return self.angle

    def search_stages(self, offset: float, count: int):
        """`count` evenly spaced angles, the first at `offset` of the spacing."""
        step = 360.0 / count
        angles = [torch.tensor(math.radians(offset * step + k * step)) for k in range(count)]
        return [lambda current: angles]

    def frame_map(self) -> Callable[[torch.Tensor], torch.Tensor]:
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.autocast(x.device.type, enabled=False):
            c, s = torch.cos(self.angle), torch.sin(self.angle)
            zero = torch.zeros_like(c)
            theta = torch.stack([torch.stack([c, -s, zero]), torch.stack([s, c, zero])])
        return _sample(x, theta, "bilinear" if self.training else "nearest", "zeros")


class AffineGenerator(SearchedLayer, nn.Module):
    """Every frame resampled through one learnable 2x3 matrix (a spatial transformer).

    `theta` takes an output pixel's (x, y) to where it is read in the input, the frame spanning
    [-1, 1] on each axis (affine_grid's convention, align_corners=False): the identity is
    [[1, 0, 0], [0, 1, 0]]; a whole-pixel shift of k pixels is 2k/W. What comes in from outside the
    frame repeats its edge (for a shift or a zoom out, the background there).
    """

    relative_search = True  # a shift or a zoom can crop what L_M would have to predict
    shortlist = 1  # the shift of each orientation and scale whose mean frame is closest, scored in full

    def __init__(self, height: int = 84, width: int = 84):
        super().__init__()
        self.size = (height, width)
        self.theta = nn.Parameter(torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))

    @property
    def searched(self) -> nn.Parameter:
        return self.theta

    def search_stages(self, offset: float, count: int):
        """The eight dihedral elements at each scale in AFFINE_SCALES with every whole-pixel shift in
        AFFINE_SHIFT on each axis, all together (a zoom and a shift chosen apart miss each other:
        unshifted, a shifted target's candidates rank a zoom-in first; on Pong, a shift 2 pixels off
        scores worse than none), the shift of each orientation and scale shortlisted by the mean
        frame; then a fine shift grid about the best."""
        h, w = self.size

        def theta(linear: torch.Tensor, dx: float, dy: float) -> torch.Tensor:
            return torch.cat([linear, torch.tensor([[2.0 * dx / w], [2.0 * dy / h]])], 1)

        def every(current: torch.Tensor) -> list[torch.Tensor]:
            return [theta(s * torch.tensor(m, dtype=torch.float32), dx, dy) for m in DIHEDRAL_XY
                    for s in AFFINE_SCALES for dy in AFFINE_SHIFT for dx in AFFINE_SHIFT]

        def fine_shifts(current: torch.Tensor) -> list[torch.Tensor]:
            x0, y0 = float(current[0, 2]) * w / 2, float(current[1, 2]) * h / 2
            return [theta(current[:, :2], x0 + dx, y0 + dy)
                    for dy in AFFINE_FINE_SHIFT for dx in AFFINE_FINE_SHIFT]

        return [every, fine_shifts]

    def shortlist_group(self, value: torch.Tensor) -> tuple[float, ...]:
        """A candidate's linear part: its orientation and scale."""
        return tuple(round(float(x), 4) for x in value[:, :2].flatten())

    def coarse_candidates(self) -> list[torch.Tensor]:
        """The eight dihedral elements, unscaled and unshifted."""
        return [torch.tensor([[m[0][0], m[0][1], 0.0], [m[1][0], m[1][1], 0.0]], dtype=torch.float32)
                for m in DIHEDRAL_XY]

    def pixel_map_error(self) -> float:
        """How far (in pixels, at the frame's corners) the map is from the nearest exact pixel map."""
        h, w = self.size
        t = self.theta.detach().double()
        exact = t.clone()
        exact[:, :2] = t[:, :2].round().clamp(-1, 1)
        if not bool((exact[:, :2].abs().sum(0) == 1).all() and (exact[:, :2].abs().sum(1) == 1).all()):
            return math.inf  # the linear part is no signed permutation
        half = torch.tensor([w / 2.0, h / 2.0], dtype=torch.float64)
        exact[:, 2] = (t[:, 2] * half).round() / half
        corners = torch.tensor([[-1.0, -1.0, 1.0], [-1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [1.0, 1.0, 1.0]],
                               dtype=torch.float64)
        return float((((t - exact) @ corners.T).T * half).abs().max())

    def frame_map(self) -> Callable[[torch.Tensor], torch.Tensor]:
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        exact = not self.training and self.pixel_map_error() < PIXEL_TOLERANCE
        return _sample(x, self.theta, "nearest" if exact else "bilinear", "border")


class IntensityGenerator(SearchedLayer, nn.Module):
    """One learnable map of grey levels: the value of each of the 256 levels, linearly interpolated
    between levels (so that a non-integer input has a gradient too); starts as the identity."""

    relative_search = True  # a flat curve leaves nothing to predict

    def __init__(self, levels: int = 256):
        super().__init__()
        self.table = nn.Parameter(torch.linspace(0.0, 1.0, levels))

    @property
    def searched(self) -> nn.Parameter:
        return self.table

    def search_stages(self, offset: float, count: int):
        """Rising curves x**g and falling ones 1 - x**g, g in INTENSITY_GAMMAS."""
        x = torch.linspace(0.0, 1.0, self.table.numel())

        def curves(current: torch.Tensor) -> list[torch.Tensor]:
            return [c for g in INTENSITY_GAMMAS for c in (x ** g, 1.0 - x ** g)]

        return [curves]

    def coarse_candidates(self) -> list[torch.Tensor]:
        """The identity and the inversion."""
        x = torch.linspace(0.0, 1.0, self.table.numel())
        return [x, 1.0 - x]

    def curve(self) -> torch.Tensor:
        """The value of every level, in [0, 1]."""
        return self.table.detach().clamp(0.0, 1.0)

    def frame_map(self) -> Callable[[torch.Tensor], torch.Tensor]:
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.autocast(x.device.type, enabled=False):
            n = self.table.numel() - 1
            v = x.float().clamp(0.0, 1.0) * n
            lo = v.detach().floor().clamp(max=n - 1)
            frac = v - lo
            i = lo.long()
            out = self.table[i] * (1.0 - frac) + self.table[i + 1] * frac
            return out.clamp(0.0, 1.0)


class Chain(nn.Module):
    """Generators applied one after the other, each mapping every frame alike and alone when all
    of them do (`frame_map`)."""

    def __init__(self, **parts: nn.Module):
        super().__init__()
        for name, part in parts.items():
            self.add_module(name, part)

    def frame_map(self) -> Callable[[torch.Tensor], torch.Tensor] | None:
        maps = [getattr(p, "frame_map", lambda: None)() for p in self.children()]
        if any(m is None for m in maps):
            return None

        def mapped(x: torch.Tensor) -> torch.Tensor:
            for m in maps:
                x = m(x)
            return x
        return mapped

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for part in self.children():
            x = part(x)
        return x
