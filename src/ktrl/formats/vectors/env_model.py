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
from ktrl.config import EnvModelConfig
from ktrl.env_model_fit import env_model_metrics, fit_epochs
from ktrl.formats.vectors.networks import mlp
from ktrl.play import Transitions

FORMAT = "ktrl.vector_env_model/1"


class VectorEnvModel(nn.Module):
    """(B,d) float32 states, (B,) int actions -> (B,d) predicted next states."""

    def __init__(self, n_actions: int, dim: int, hidden: int = 128):
        super().__init__()
        self.arch = {"n_actions": n_actions, "dim": dim, "hidden": hidden}
        self.n_actions = n_actions
        self.net = mlp([dim + n_actions, hidden, hidden, dim], nn.ReLU)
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


def train_vector_env_model(data: Transitions, split: tuple[np.ndarray, np.ndarray], n_actions: int,
                           cfg: EnvModelConfig, device: torch.device, rng: np.random.Generator,
                           ckpt: Checkpointer | None = None) -> tuple[VectorEnvModel, dict[str, Any]]:
    """Fit F (cfg.hidden units) with squared error on the normalised change; L1 on the held-out
    split (`fit_epochs`: checkpoints, resume). `split` is (training rows, held-out rows)."""
    train_idx, val_idx = split
    model = VectorEnvModel(n_actions, data.obs.shape[1], cfg.hidden)
    model.fit_scales(data.obs[train_idx], data.next_obs[train_idx])
    model.to(device)
    obs_all, act_all = torch.from_numpy(data.obs), torch.from_numpy(data.action)
    next_all = torch.from_numpy(data.next_obs)

    def batch_loss(b: np.ndarray) -> torch.Tensor:
        i = torch.from_numpy(b)
        obs, act = obs_all[i].to(device), act_all[i].to(device)
        target = (next_all[i].to(device) - obs) / model.delta_std
        return (model.delta(obs, act) - target).pow(2).mean()

    history = fit_epochs(model, train_idx, cfg, rng, batch_loss,
                         lambda: evaluate_vector_env_model(model, data, val_idx, rng), ckpt)
    final = evaluate_vector_env_model(model, data, val_idx, rng)
    metrics = env_model_metrics(final, train_idx, val_idx, history)
    return model.eval(), metrics
