"""The environment model F_S of a vector-state task: (s_t, a_t) -> s_t+1, learned from M_S.

An MLP of (s_t, one-hot a_t) predicts the change s_t+1 - s_t, in units of the change's per-
dimension spread on the training split; the last layer starts at zero, so F starts as the copy
baseline (s_t+1 = s_t) and learns the dynamics. The normalisation constants are buffers of the
module, fixed after fitting, so F_S stays differentiable in s for L_M. The same metrics as the
frame model: held-out L1 beside the copy baseline and beside F fed other actions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.env_model import EnvModelSettings, env_model_metrics, resume_epochs, save_epoch, split_indices
from ktrl.play import Transitions
from ktrl.vector_networks import _mlp

VECTOR_FORMAT = "ktrl.vector_env_model/1"


class VectorEnvModel(nn.Module):
    """(B,d) float32 states, (B,) int actions -> (B,d) predicted next states."""

    def __init__(self, n_actions: int, dim: int, hidden: int = 128):
        super().__init__()
        self.arch = {"n_actions": n_actions, "dim": dim, "hidden": hidden}
        self.n_actions = n_actions
        self.net = _mlp([dim + n_actions, hidden, hidden, dim], nn.ReLU)
        self.register_buffer("state_mean", torch.zeros(dim))
        self.register_buffer("state_std", torch.ones(dim))
        self.register_buffer("delta_std", torch.ones(dim))
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def fit_scales(self, obs: np.ndarray, next_obs: np.ndarray) -> None:
        delta = next_obs - obs
        self.state_mean.copy_(torch.from_numpy(obs.mean(0)))
        self.state_std.copy_(torch.from_numpy(obs.std(0) + 1e-6))
        self.delta_std.copy_(torch.from_numpy(delta.std(0) + 1e-6))

    def delta(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The predicted change in units of delta_std."""
        x = (obs.float() - self.state_mean) / self.state_std
        onehot = F.one_hot(action.long(), self.n_actions).float()
        return self.net(torch.cat([x, onehot], 1))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return obs.float() + self.delta(obs, action) * self.delta_std


def evaluate_vector_env_model(model: VectorEnvModel, data: Transitions, idx: np.ndarray,
                              rng: np.random.Generator) -> dict[str, float]:
    """Mean L1 over dimensions on `idx`: F, the copy baseline, F fed other actions."""
    model.eval()
    obs, act = torch.from_numpy(data.obs[idx]), torch.from_numpy(data.action[idx])
    true = torch.from_numpy(data.next_obs[idx])
    other = (act + torch.from_numpy(rng.integers(1, model.n_actions, len(idx)))) % model.n_actions
    with torch.no_grad():
        pred, pred_other = model(obs, act), model(obs, other)
    return {"l1": float((pred - true).abs().mean()), "copy": float((obs - true).abs().mean()),
            "shuffled": float((pred_other - true).abs().mean()),
            "sensitivity": float((pred_other - pred).abs().mean())}


def train_vector_env_model(data: Transitions, n_actions: int, cfg: EnvModelSettings, hidden: int,
                           device: torch.device, seed: int,
                           ckpt: Checkpointer | None = None) -> tuple[VectorEnvModel, dict[str, Any]]:
    """Fit F with Adam and squared error on the normalised change; L1 on the held-out split.
    With `ckpt`, the state after every epoch is saved and a killed run resumes from it."""
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    train_idx, val_idx = split_indices(len(data.action), cfg.val_fraction, rng)
    model = VectorEnvModel(n_actions, data.obs.shape[1], hidden)
    model.fit_scales(data.obs[train_idx], data.next_obs[train_idx])
    model.to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    total = cfg.epochs * max(1, len(train_idx) // cfg.batch_size)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: 1.0 - i / max(1, total))
    history, start = resume_epochs(ckpt, model, opt, sched, rng)
    obs_all, act_all = torch.from_numpy(data.obs), torch.from_numpy(data.action)
    next_all = torch.from_numpy(data.next_obs)
    for epoch in range(start, cfg.epochs):
        model.train()
        perm = rng.permutation(train_idx)
        running, count = 0.0, 0
        for i in range(0, len(perm), cfg.batch_size):
            b = torch.from_numpy(perm[i:i + cfg.batch_size])
            obs, act = obs_all[b].to(device), act_all[b].to(device)
            target = (next_all[b].to(device) - obs) / model.delta_std
            loss = (model.delta(obs, act) - target).pow(2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            running, count = running + float(loss.detach()) * len(b), count + len(b)
        val = evaluate_vector_env_model(model, data, val_idx, rng)
        history.append({"epoch": epoch + 1, "train_mse": running / max(1, count), "val_l1": val["l1"]})
        save_epoch(ckpt, model, opt, sched, rng, history)
    final = evaluate_vector_env_model(model, data, val_idx, rng)
    metrics = env_model_metrics(final, train_idx, val_idx, history)
    return model.eval(), metrics
