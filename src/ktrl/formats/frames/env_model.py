"""The environment model F_S: (s_t, a_t) -> s_t+1 on the source task, learned from M_S.

F predicts only the newest frame and shifts the stack: the first three frames of s_t+1 are the
last three of s_t, exactly, so spending capacity on them would be waste. The new frame is the last
frame of s_t plus a learned change, squashed into [0, 1], which makes "nothing moved" the easy
default that the network improves on. Frames are float32 in [0, 1], as everywhere.

In use (eval mode) a predicted change smaller than `dead_zone` is snapped to zero. The network
learns the moving objects well, but leaves a faint haze of tiny changes over the static 99% of the
frame, which cost more L1 than the objects gain (docs/env-model.md). Training sees the smooth
change, so that every pixel has a gradient; moving objects differ from the background by more
than 0.1.

F uses BatchNorm, as the paper: the action enters as constant planes, and instance norm would
subtract exactly that per-channel constant again, leaving F blind to the action.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.config import EnvModelConfig
from ktrl.env_model_fit import batches, env_model_metrics, fit_epochs
from ktrl.formats.frames.generators import ResnetGenerator, init_weights
from ktrl.play import Transitions
from ktrl.runtime import bf16_autocast
from ktrl.unit_range import to_unit

FORMAT = "ktrl.env_model/1"


class EnvModel(nn.Module):
    """(B,4,84,84) float32 in [0,1] or uint8, (B,) int actions -> (B,4,84,84) float32 in [0,1]."""

    def __init__(self, n_actions: int, filters: int = 16, blocks: int = 4, norm: str = "batch",
                 dead_zone: float = 0.0):
        super().__init__()
        self.arch = {"n_actions": n_actions, "filters": filters, "blocks": blocks, "norm": norm,
                     "dead_zone": dead_zone}
        self.dead_zone = dead_zone
        self.net = ResnetGenerator(4, 1, filters, blocks, norm, n_actions=n_actions,
                                   action_block=blocks // 2, squash=False)

    def reset_parameters(self) -> None:
        """N(0, 0.02) weights, and a zero last layer: F starts as the copy baseline and learns
        the changes (a random last layer would start it far worse than copying)."""
        init_weights(self)
        last = self.net.up[-1]
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def new_frame(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """(B,4,H,W), (B,) -> (B,1,H,W): the predicted newest frame of s_t+1."""
        x = to_unit(obs)
        change = torch.tanh(self.net(x, action))
        if not self.training and self.dead_zone > 0:
            change = torch.nn.functional.hardshrink(change, self.dead_zone)
        return (x[:, -1:] + change).clamp(0.0, 1.0)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = to_unit(obs)
        return torch.cat([x[:, 1:], self.new_frame(x, action)], 1)


def change_weighted_mse(pred: torch.Tensor, true: torch.Tensor, last: torch.Tensor,
                        change_weight: float, threshold: float = 0.02) -> torch.Tensor:
    """mean w (pred - true)^2 with w = 1 + change_weight where the true new frame differs from
    the last frame by more than `threshold`.

    Only a few pixels change per step (ball, paddles). Plain L1, which seeks the median, learned to
    predict that nothing moves, and so did plain squared error in as many steps (no gain on the
    copy baseline, no dependence on the action: docs/env-model.md); weighting the pixels that move
    makes the change itself the thing to learn.
    """
    w = 1.0 + change_weight * ((true - last).abs() > threshold).float()
    return (w * (pred - true).pow(2)).mean()


def evaluate_env_model(model: EnvModel, data: Transitions, idx: np.ndarray, rng: np.random.Generator,
                       batch: int = 256) -> dict[str, float]:
    """Mean L1 of the predicted new frame on `idx`, beside the copy baseline (s_t+1's new frame
    = s_t's last frame) and the same model fed other actions (does it use the action?)."""
    model.eval()
    sums = {"l1": 0.0, "copy": 0.0, "shuffled": 0.0, "sensitivity": 0.0}
    n_actions = model.arch["n_actions"]
    with torch.no_grad():
        for b in batches(idx, batch):
            obs = torch.from_numpy(data.obs[b])
            act = torch.from_numpy(data.action[b])
            true = to_unit(torch.from_numpy(data.next_obs[b][:, -1:]))
            pred = model.new_frame(obs, act)
            other = (act + torch.from_numpy(rng.integers(1, n_actions, len(b)))) % n_actions
            pred_other = model.new_frame(obs, other)
            sums["l1"] += float((pred - true).abs().mean((1, 2, 3)).sum())
            sums["copy"] += float((to_unit(obs[:, -1:]) - true).abs().mean((1, 2, 3)).sum())
            sums["shuffled"] += float((pred_other - true).abs().mean((1, 2, 3)).sum())
            sums["sensitivity"] += float((pred_other - pred).abs().mean((1, 2, 3)).sum())
    return {k: v / len(idx) for k, v in sums.items()}


def train_env_model(data: Transitions, split: tuple[np.ndarray, np.ndarray], n_actions: int,
                    cfg: EnvModelConfig, device: torch.device, rng: np.random.Generator,
                    ckpt: Checkpointer | None = None) -> tuple[EnvModel, dict[str, Any]]:
    """Fit F on the training split with squared error on the new frame, weighted where it moves;
    measure L1 on the held-out split (`fit_epochs`: checkpoints, resume). `split` is
    (training rows, held-out rows), as `split_indices` draws them."""
    train_idx, val_idx = split
    model = EnvModel(n_actions, cfg.filters, cfg.blocks, dead_zone=cfg.dead_zone).to(device)
    model.reset_parameters()

    def batch_loss(b: np.ndarray) -> torch.Tensor:
        b = np.sort(b)  # ascending rows: reads in memory order
        obs = torch.from_numpy(data.obs[b]).to(device)
        act = torch.from_numpy(data.action[b]).to(device)
        true = to_unit(torch.from_numpy(data.next_obs[b][:, -1:]).to(device))
        with bf16_autocast(device, cfg.bf16):
            pred = model.new_frame(obs, act)
        return change_weighted_mse(pred.float(), true, to_unit(obs[:, -1:]), cfg.change_weight)

    # BatchNorm needs two states in a batch.
    history = fit_epochs(model, train_idx, cfg, rng, batch_loss,
                         lambda: evaluate_env_model(model, data, val_idx, rng), ckpt, min_batch=2)
    final = evaluate_env_model(model, data, val_idx, rng)
    zone, model.dead_zone = model.dead_zone, 0.0
    smooth = evaluate_env_model(model, data, val_idx, rng)
    model.dead_zone = zone
    metrics = env_model_metrics(final, train_idx, val_idx, history,
                                {"val_l1_without_dead_zone": smooth["l1"], "dead_zone": model.dead_zone})
    return model.eval(), metrics
