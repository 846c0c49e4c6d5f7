import numpy as np
import torch

from ktrl.env_model_fit import split_indices
from ktrl.formats.frames.env_model import EnvModel, change_weighted_mse


def test_change_weighted_mse_by_hand():
    last = torch.tensor([0.0, 0.0])
    true = torch.tensor([0.0, 1.0])  # the second pixel changed
    pred = torch.tensor([0.5, 0.5])
    # weights (1, 1 + 4): mean(1 * 0.25, 5 * 0.25) = 0.75
    torch.testing.assert_close(change_weighted_mse(pred, true, last, 4.0), torch.tensor(0.75))
    torch.testing.assert_close(change_weighted_mse(pred, true, last, 0.0), torch.tensor(0.25))


def test_starts_as_the_copy_baseline_and_shifts_the_stack():
    model = EnvModel(6, 4, 2)
    model.reset_parameters()
    model.eval()
    obs = torch.randint(0, 256, (3, 4, 84, 84), dtype=torch.uint8)
    out = model(obs, torch.tensor([0, 1, 5]))
    x = obs.float() / 255
    assert out.shape == (3, 4, 84, 84) and out.dtype == torch.float32
    torch.testing.assert_close(out[:, :3], x[:, 1:])
    torch.testing.assert_close(out[:, 3], x[:, 3])  # zero last layer: predicts no change


def test_held_out_split_is_disjoint_and_complete():
    train, val = split_indices(100, 0.1, np.random.default_rng(0))
    assert len(val) == 10 and not set(train) & set(val) and len(train) + len(val) == 100


def test_dead_zone_snaps_small_changes_in_use_only():
    model = EnvModel(6, 4, 2, dead_zone=0.05)
    model.reset_parameters()
    last = model.net.up[-1]
    torch.nn.init.constant_(last.bias, 0.03)  # a haze: every pixel changes by tanh(0.03) < 0.05
    obs = torch.full((2, 4, 84, 84), 100, dtype=torch.uint8)
    act = torch.tensor([0, 1])
    model.eval()
    torch.testing.assert_close(model.new_frame(obs, act), obs[:, -1:].float() / 255)
    model.train()
    assert (model.new_frame(obs, act) > obs[:, -1:].float() / 255 + 0.02).all()
    torch.nn.init.constant_(last.bias, 0.2)  # a real change survives the zone
    model.eval()
    assert (model.new_frame(obs, act) > obs[:, -1:].float() / 255 + 0.15).all()
