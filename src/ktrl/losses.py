"""Pure loss and target functions of Q-learning. They return tensors; callers run backward()."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def td_target(reward: torch.Tensor, next_q_max: torch.Tensor, terminated: torch.Tensor,
              gamma: float) -> torch.Tensor:
    """One-step target of Algorithm 1: y = r + gamma * (1 - terminated) * max_a' Q_target(s', a').

    All inputs (B,); `terminated` bool or {0,1}. A truncated (not terminated) game still bootstraps.
    """
    return reward + gamma * (1.0 - terminated.float()) * next_q_max


def huber_loss(pred: torch.Tensor, target: torch.Tensor, delta: float = 1.0) -> torch.Tensor:
    """Mean Huber loss: 0.5 e^2 where |e| <= delta, else delta (|e| - 0.5 delta), e = pred - target."""
    return F.huber_loss(pred, target, delta=delta)


def q_lambda_returns(reward: torch.Tensor, next_value: torch.Tensor, cut: torch.Tensor,
                     gamma: float, lam: float) -> torch.Tensor:
    """Peng's Q(lambda) returns over a rollout, computed backwards in time.

    reward, next_value, cut: (T,N). `next_value[t]` is max_a Q(s_{t+1}, a), already 0 where the
    game terminated at t; `cut[t]` is true where the game ended at t (terminated or truncated), so
    that no return flows across games.
        G_{T-1} = r_{T-1} + gamma * V_{T-1}
        G_t     = r_t + gamma * ((1 - lam) V_t + lam G_{t+1})     if not cut[t]
        G_t     = r_t + gamma * V_t                                if cut[t]
    """
    returns = torch.empty_like(reward)
    g = next_value[-1]
    for t in range(reward.shape[0] - 1, -1, -1):
        blend = torch.where(cut[t], next_value[t], (1.0 - lam) * next_value[t] + lam * g)
        g = reward[t] + gamma * blend
        returns[t] = g
    return returns
