"""G_T in use with its change kept only where the frame stack stands still.

The published visual variants of Breakout (`constant_rectangle`, `green_lines`, `moving_square`)
draw a mark that stays where it is over a frame stack of 4 agent steps; what the game itself moves
(the ball, the paddle) does not. A learnt G_T that removes the mark can also change those moving
parts: on paired states (`ktrl.g_t_check`), the kept moving-square G_T erred about as much on the
pixels that move, which the transform leaves alone, as on the square's own, and the green-lines
G_T ten times as much as on the lines' pixels. `StillGate(g)` gives g's
output at each pixel whose grey level is the same in every frame of the stack, and the target's
own pixel elsewhere, so that whatever moves reaches Q_S exactly as the target shows it.

This is a prior about the target, applied in use (`evaluate.still_gate`), not learnt: it fits a
change that holds still over a stack. A change that moves (a mark that follows the ball, a
rotation of the whole screen, which moves the ball's pixels too) is the target's own moving part
to it, and passes unchanged.
"""

from __future__ import annotations

import torch
from torch import nn

from ktrl.config import ConfigError
from ktrl.formats.base import StateFormat


def still_pixels(x: torch.Tensor) -> torch.Tensor:
    """(B,C,H,W) -> (B,1,H,W) bool: the pixels whose value is the same in all C frames."""
    return (x == x[:, :1]).all(1, keepdim=True)


class StillGate(nn.Module):
    """g's output where the stack is still (`still_pixels`), the input elsewhere."""

    def __init__(self, g: nn.Module):
        super().__init__()
        self.g = g

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.g(x)
        return torch.where(still_pixels(x), y.to(x.dtype), x)


def still_gated(g: nn.Module, fmt: StateFormat, where: str = "evaluate.still_gate") -> StillGate:
    """g behind the gate; a one-line error for states that are not pictures (stacks of frames)."""
    if not fmt.pictured:
        raise ConfigError(f"{where}: true applies to stacks of frames, not to {fmt.kind_words}; use false")
    return StillGate(g)
