"""ktrl.still_gate: G_T's change only where the frame stack is still, on hand-made stacks and on
paired real Pong states."""

import json

import pytest
import torch
import yaml
from conftest import tiny_params
from torch import nn

from ktrl import g_t_check, movie
from ktrl.config import ConfigError, Params, parse
from ktrl.formats.frames.format import FRAMES
from ktrl.formats.frames.generators import build_generator
from ktrl.formats.frames.networks import QNetwork
from ktrl.formats.registry import save_generator, save_qnetwork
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


def test_behind_the_gate_a_g_t_that_dims_everything_errs_less_on_pongs_moving_pixels(tmp_path, capsys):
    data = tiny_params()
    data["target"]["transform"] = "identity"
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    params = parse(Params, data, "params.yaml: ")
    torch.manual_seed(0)
    save_qnetwork(tmp_path / "q.pt", QNetwork(6, params.source.width, params.source.layer_norm), {})
    g = build_generator("resnet_skip", 4, 1, downsampling=0, framewise=True)
    with torch.no_grad():
        g.frame.up[-1].bias.fill_(-0.2)  # every pixel 0.2 darker
    save_generator(tmp_path / "g.pt", g, {})
    common = ["--params", str(tmp_path / "params.yaml"), "--q-source", str(tmp_path / "q.pt"),
              "--g-target", str(tmp_path / "g.pt"), "--steps", "4"]
    for extra, out in (([], "plain.json"), (["--still-gate"], "gated.json")):
        g_t_check.main([*common, *extra, "--out", str(tmp_path / out)])
    plain, gated = (json.loads((tmp_path / n).read_text()) for n in ("plain.json", "gated.json"))
    assert plain["mean_abs_error"]["moving in s"] > 0.0 and "still_gate" not in plain
    # "moving in s" also holds pixels of the oldest frame that moved before it, still in the stack.
    assert gated["mean_abs_error"]["moving in s"] < plain["mean_abs_error"]["moving in s"] / 2
    assert 0.0 < gated["mean_abs_error"]["the rest"] < plain["mean_abs_error"]["the rest"]
    assert gated["still_gate"] is True
    assert "behind the still gate" in capsys.readouterr().out
    data["evaluate"]["still_gate"] = True  # as a -still preset sets it: checked as evaluate plays it
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    g_t_check.main([*common, "--out", str(tmp_path / "own.json")])
    assert json.loads((tmp_path / "own.json").read_text()) == gated
    gif = movie.write_movie(parse(Params, data, "params.yaml: "), tmp_path / "q.pt", tmp_path / "g.pt",
                            tmp_path / "m.gif", steps=4, still_gate=True)
    assert gif.stat().st_size > 0
