"""ktrl.still_gate: G_T's change only where the frame stack is still, on hand-made stacks and on
real Pong stacks (through g_t_check: tests/test_g_t_check.py)."""


import pytest
import torch
from conftest import tiny_params
from torch import nn

from ktrl.config import ConfigError, Params, parse
from ktrl.formats.frames.format import FRAMES
from ktrl.formats.vectors.format import VECTORS
from ktrl.still_gate import StillGate, still_gated, still_pixels


class Blackout(nn.Module):
    """A 'generator' that maps every pixel to black."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(x)


def _stack() -> torch.Tensor:
    """(1,4,5,5): a mark at (1,1) in every frame, a ball at (3,c) moving one column per frame."""
    x = torch.zeros(1, 4, 5, 5)
    x[0, :, 1, 1] = 0.6
    for f in range(4):
        x[0, f, 3, f] = 0.9
    return x


def test_still_pixels_are_those_the_same_in_every_frame():
    still = still_pixels(_stack())[0, 0]
    assert still.shape == (5, 5) and still[1, 1] and still[0, 0]
    assert not still[3, :4].any() and still[3, 4]  # every column the ball visited, and not the last


def test_the_gate_keeps_what_moves_and_lets_g_change_what_stands_still():
    x = _stack()
    y = StillGate(Blackout())(x)
    assert torch.equal(y[:, :, 3, :4], x[:, :, 3, :4])  # the ball, exactly as it came
    assert (y[:, :, 1, 1] == 0).all()  # the mark, removed
    assert (y[:, :, 3, 4] == 0).all() and (y[:, :, 0] == 0).all()


def test_on_real_pong_stacks_the_gated_output_is_the_target_wherever_a_frame_differs():
    data = tiny_params()
    params = parse(Params, data, "params.yaml: ")
    with FRAMES.open_envs(params.env, 2, 5) as envs:
        envs.reset()
        for _ in range(30):
            obs = envs.step(torch.randint(0, envs.n_actions, (2,)).numpy()).obs
    x = torch.from_numpy(obs).float() / 255
    y = StillGate(Blackout())(x)
    moving = ~still_pixels(x).expand_as(x)
    assert moving.any() and torch.equal(y[moving], x[moving]) and (y[~moving] == 0).all()


def test_the_gate_applies_to_frame_stacks_alone():
    assert isinstance(still_gated(Blackout(), FRAMES), StillGate)
    with pytest.raises(ConfigError, match="^evaluate.still_gate: true applies to stacks of frames, not to "
                                          "vector states; use false$"):
        still_gated(Blackout(), VECTORS)
