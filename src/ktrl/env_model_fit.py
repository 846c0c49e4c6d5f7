"""Fitting an environment model F_S, whatever its state format: the held-out split, the epochs
(Adam, a linearly decaying rate, a checkpoint after every epoch) and the metrics. Each format
gives the loss of a minibatch and the held-out figures; `formats/*/env_model.py` build on this."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.config import EnvModelConfig
from ktrl.progress import Progress


def split_indices(n: int, val_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random held-out split: (train indices, validation indices), both non-empty."""
    perm = rng.permutation(n)
    n_val = min(n - 1, max(1, round(n * val_fraction)))
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def batches(idx: np.ndarray, size: int) -> Iterator[np.ndarray]:
    for i in range(0, len(idx), size):
        yield idx[i:i + size]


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


def fit_epochs(model: nn.Module, train_idx: np.ndarray, cfg: EnvModelConfig, rng: np.random.Generator,
               batch_loss: Callable[[np.ndarray], torch.Tensor], validate: Callable[[], dict[str, float]],
               ckpt: Checkpointer | None = None, min_batch: int = 1) -> list[dict[str, Any]]:
    """Fit `model` for cfg.epochs passes over `train_idx` in shuffled minibatches of
    cfg.batch_size (those smaller than `min_batch` skipped), Adam at cfg.lr decayed linearly to 0;
    after every epoch `validate()` gives the held-out figures and the state is checkpointed. A run
    killed part-way resumes from the last finished epoch. Returns the history, one dict per epoch."""
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    total = cfg.epochs * max(1, len(train_idx) // cfg.batch_size)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: 1.0 - i / max(1, total))
    history, start = resume_epochs(ckpt, model, opt, sched, rng)
    per_epoch = sum(1 for b in batches(train_idx, cfg.batch_size) if len(b) >= min_batch)
    progress = Progress(cfg.epochs * per_epoch, "batch", "train_env_model", initial=start * per_epoch)
    for epoch in range(start, cfg.epochs):
        model.train()
        perm = rng.permutation(train_idx)
        running, count = 0.0, 0
        for b in batches(perm, cfg.batch_size):
            if len(b) < min_batch:
                continue
            loss = batch_loss(b)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            running, count = running + float(loss.detach()) * len(b), count + len(b)
            progress.update(1, epoch=epoch + 1, mse=running / count)
        val = validate()
        history.append({"epoch": epoch + 1, "train_mse": running / max(1, count), "val_l1": val["l1"]})
        save_epoch(ckpt, model, opt, sched, rng, history)
        progress.update(0, val_l1=val["l1"])
    progress.close()
    return history


def env_model_metrics(final: dict[str, float], train_idx: np.ndarray, val_idx: np.ndarray,
                      history: list[dict[str, Any]], extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """metrics/env_model.json from a format's held-out figures: L1 of F (l1), of the copy baseline
    (copy), of F fed other actions (shuffled), and between F's two predictions (sensitivity)."""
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
