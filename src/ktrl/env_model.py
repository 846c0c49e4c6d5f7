"""The environment model F_S: (s_t, a_t) -> s_t+1 on the source task, learned from M_S.

F predicts only the newest frame and shifts the stack: the first three frames of s_t+1 are the
last three of s_t, exactly, so spending capacity on them would be waste. The new frame is the last
frame of s_t plus a learned change, squashed into [0, 1], which makes "nothing moved" the easy
default that the network improves on. Frames are float32 in [0, 1], as everywhere.

In use (eval mode) a predicted change smaller than `dead_zone` is snapped to zero. The network
learns the moving objects well, but leaves a faint haze of tiny changes over the static 99% of the
frame, which cost more L1 than the objects gain (measured here: L1 0.00173 with the haze, 0.00033
without, copy baseline 0.00096). Training sees the smooth change, so that every pixel has a
gradient; moving objects differ from the background by more than 0.1.

F uses BatchNorm, as the paper: the action enters as constant planes, and instance norm would
subtract exactly that per-channel constant again, leaving F blind to the action.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.gan_networks import ResnetGenerator, init_weights
from ktrl.modelio import load_module, save_module
from ktrl.networks import to_unit
from ktrl.play import Transitions
from ktrl.progress import Progress

_FORMAT = "ktrl.env_model/1"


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


@dataclass(frozen=True)
class EnvModelSettings:
    """What train_env_model needs (the env_model section of params.yaml)."""

    filters: int
    blocks: int
    epochs: int
    batch_size: int
    lr: float
    val_fraction: float
    change_weight: float
    dead_zone: float
    bf16: bool


def change_weighted_mse(pred: torch.Tensor, true: torch.Tensor, last: torch.Tensor,
                        change_weight: float, threshold: float = 0.02) -> torch.Tensor:
    """mean w (pred - true)^2 with w = 1 + change_weight where the true new frame differs from
    the last frame by more than `threshold`.

    Only a few pixels change per step (ball, paddles). Plain L1, which seeks the median, learned to
    predict that nothing moves, and so did plain squared error in as many steps (measured here:
    no gain on the copy baseline, no dependence on the action); weighting the pixels that move
    makes the change itself the thing to learn.
    """
    w = 1.0 + change_weight * ((true - last).abs() > threshold).float()
    return (w * (pred - true).pow(2)).mean()


def split_indices(n: int, val_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random held-out split: (train indices, validation indices), both non-empty."""
    perm = rng.permutation(n)
    n_val = min(n - 1, max(1, round(n * val_fraction)))
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def _batches(idx: np.ndarray, size: int):
    for i in range(0, len(idx), size):
        yield idx[i:i + size]


def evaluate_env_model(model: EnvModel, data: Transitions, idx: np.ndarray, rng: np.random.Generator,
                       batch: int = 256) -> dict[str, float]:
    """Mean L1 of the predicted new frame on `idx`, beside the copy baseline (s_t+1's new frame
    = s_t's last frame) and the same model fed other actions (does it use the action?)."""
    model.eval()
    sums = {"l1": 0.0, "copy": 0.0, "shuffled": 0.0, "sensitivity": 0.0}
    n_actions = model.arch["n_actions"]
    with torch.no_grad():
        for b in _batches(idx, batch):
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


def resume_epochs(ckpt: Checkpointer | None, model: nn.Module, opt: torch.optim.Optimizer,
                  sched: torch.optim.lr_scheduler.LRScheduler,
                  rng: np.random.Generator) -> tuple[list[dict[str, Any]], int]:
    """Restore an environment model's training from its last finished epoch, if `ckpt` holds one;
    returns (history so far, first epoch to run)."""
    saved = ckpt.load() if ckpt is not None else None
    if saved is None:
        return [], 0
    model.load_state_dict(saved["model"])
    opt.load_state_dict(saved["opt"])
    sched.load_state_dict(saved["sched"])
    rng.bit_generator.state = saved["rng"]
    print(f"resuming from checkpoint at epoch {saved['epoch']}", file=sys.stderr)
    return saved["history"], saved["epoch"]


def save_epoch(ckpt: Checkpointer | None, model: nn.Module, opt: torch.optim.Optimizer,
               sched: torch.optim.lr_scheduler.LRScheduler, rng: np.random.Generator,
               history: list[dict[str, Any]]) -> None:
    """Checkpoint the state after the epoch that `history` ends with."""
    if ckpt is not None:
        ckpt.save({"model": model.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                   "rng": rng.bit_generator.state, "history": history, "epoch": history[-1]["epoch"]})


def env_model_metrics(final: dict[str, float], train_idx: np.ndarray, val_idx: np.ndarray,
                      history: list[dict[str, Any]], extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """metrics/env_model.json from the held-out figures of `evaluate_*env_model`."""
    return {
        "val_l1": final["l1"],
        "copy_baseline_val_l1": final["copy"],
        "val_l1_other_action": final["shuffled"],
        "action_sensitivity_l1": final["sensitivity"],
        "improvement_over_copy": 1.0 - final["l1"] / max(final["copy"], 1e-12),
        **(extra or {}),
        "train_transitions": len(train_idx),
        "val_transitions": len(val_idx),
        "history": history,
    }


def train_env_model(data: Transitions, n_actions: int, cfg: EnvModelSettings, device: torch.device,
                    seed: int, ckpt: Checkpointer | None = None) -> tuple[EnvModel, dict[str, Any]]:
    """Fit F on the training split with Adam and squared error on the new frame; measure L1 on
    the held-out split. With `ckpt`, the state after every epoch is saved, and a run killed
    part-way resumes from the last finished epoch."""
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    train_idx, val_idx = split_indices(len(data.action), cfg.val_fraction, rng)
    model = EnvModel(n_actions, cfg.filters, cfg.blocks, dead_zone=cfg.dead_zone).to(device)
    model.reset_parameters()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    total = cfg.epochs * max(1, len(train_idx) // cfg.batch_size)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: 1.0 - i / max(1, total))
    history, start = resume_epochs(ckpt, model, opt, sched, rng)
    per_epoch = sum(1 for b in _batches(train_idx, cfg.batch_size) if len(b) >= 2)
    progress = Progress(cfg.epochs * per_epoch, "batch", "train_env_model", initial=start * per_epoch)
    for epoch in range(start, cfg.epochs):
        model.train()
        perm = rng.permutation(train_idx)
        running, count = 0.0, 0
        for b in _batches(perm, cfg.batch_size):
            if len(b) < 2:
                continue
            b = np.sort(b)  # ascending rows: reads in memory order
            obs = torch.from_numpy(data.obs[b]).to(device)
            act = torch.from_numpy(data.action[b]).to(device)
            true = to_unit(torch.from_numpy(data.next_obs[b][:, -1:]).to(device))
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=cfg.bf16):
                pred = model.new_frame(obs, act)
            loss = change_weighted_mse(pred.float(), true, to_unit(obs[:, -1:]), cfg.change_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            running, count = running + float(loss.detach()) * len(b), count + len(b)
            progress.update(1, epoch=epoch + 1, mse=running / count)
        val = evaluate_env_model(model, data, val_idx, rng)
        history.append({"epoch": epoch + 1, "train_mse": running / max(1, count), "val_l1": val["l1"]})
        save_epoch(ckpt, model, opt, sched, rng, history)
        progress.update(0, val_l1=val["l1"])
    progress.close()
    final = evaluate_env_model(model, data, val_idx, rng)
    zone, model.dead_zone = model.dead_zone, 0.0
    smooth = evaluate_env_model(model, data, val_idx, rng)
    model.dead_zone = zone
    metrics = env_model_metrics(final, train_idx, val_idx, history,
                                {"val_l1_without_dead_zone": smooth["l1"], "dead_zone": model.dead_zone})
    return model.eval(), metrics


def save_env_model(path: str | Path, model: nn.Module, meta: dict[str, Any]) -> None:
    from ktrl.vector_env_model import VECTOR_FORMAT, VectorEnvModel

    save_module(path, VECTOR_FORMAT if isinstance(model, VectorEnvModel) else _FORMAT, model, meta)


def load_env_model(path: str | Path, device: torch.device | str = "cpu") -> nn.Module:
    """F_S of frames (EnvModel) or of vector states (VectorEnvModel), whichever the file holds."""
    from ktrl.vector_env_model import VECTOR_FORMAT, VectorEnvModel

    return load_module(path, {_FORMAT: EnvModel, VECTOR_FORMAT: VectorEnvModel}, None,
                       "train_env_model", device)[0]
