"""Pure loss functions of the RL-specific CycleGAN. Each returns a scalar tensor; callers weight
them and run backward(). Frames are float32 in [0, 1].

    L = L_GAN + lambda_cyc * L_cyc + lambda_q * L_Q + lambda_m * L_M
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import torch
import torch.nn.functional as F

GanMode = Literal["lsgan", "log"]


def gan_loss(logits: torch.Tensor, real: bool, mode: GanMode) -> torch.Tensor:
    """Discriminator loss against an all-real or all-fake label, broadcast over every patch.

    lsgan: mean (D(x) - y)^2 with y in {1, 0} (the authors' code); log: binary cross-entropy on
    logits, -mean[y log sigmoid(D) + (1 - y) log(1 - sigmoid(D))] (the paper's formula).
    """
    target = torch.full_like(logits, 1.0 if real else 0.0)
    if mode == "lsgan":
        return F.mse_loss(logits, target)
    return F.binary_cross_entropy_with_logits(logits, target)


def motion_weights(x: torch.Tensor, change_weight: float, threshold: float = 0.02) -> torch.Tensor:
    """1 + change_weight at the pixels whose value changes within the frame stack (by more than
    `threshold` between its brightest and darkest frame), 1 elsewhere; (B,C,H,W) -> (B,1,H,W).

    In Pong these are the ball's trail and the moving paddles: a few dozen of 7,056 pixels.
    """
    moving = (x.amax(1, keepdim=True) - x.amin(1, keepdim=True)) > threshold
    return 1.0 + change_weight * moving.to(x.dtype)


def cycle_loss(real_s: torch.Tensor, rec_s: torch.Tensor, real_t: torch.Tensor,
               rec_t: torch.Tensor, change_weight: float = 0.0) -> torch.Tensor:
    """L_cyc = E|G_T(G_S(s_S)) - s_S| + E|G_S(G_T(s_T)) - s_T|.

    With `change_weight` > 0 each pixel's error is weighted by `motion_weights` of the real
    state, so that the few pixels that move weigh as much as the static court; 0 is the paper's
    unweighted term exactly.
    """
    if change_weight == 0.0:
        return (rec_s - real_s).abs().mean() + (rec_t - real_t).abs().mean()
    return ((motion_weights(real_s, change_weight) * (rec_s - real_s).abs()).mean()
            + (motion_weights(real_t, change_weight) * (rec_t - real_t).abs()).mean())


def q_loss(q_net: Callable[[torch.Tensor], torch.Tensor], real_s: torch.Tensor,
           rec_s: torch.Tensor) -> torch.Tensor:
    """L_Q = E_{s in M_S, all a} |Q_S(G_T(G_S(s)), a) - Q_S(s, a)|; Q_S(s) is a fixed target."""
    with torch.no_grad():
        q_real = q_net(real_s)
    return (q_net(rec_s) - q_real).abs().mean()


def model_loss(env_model: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], mapped_t: torch.Tensor,
               action_t: torch.Tensor, mapped_next_t: torch.Tensor) -> torch.Tensor:
    """L_M = E_{(s_t, a_t, s_t+1) in M_T} |F_S(G_T(s_t), a_t) - G_T(s_t+1)| (identity action map)."""
    return (env_model(mapped_t, action_t) - mapped_next_t).abs().mean()


def weighted_sum(terms: dict[str, torch.Tensor], weights: dict[str, float]) -> torch.Tensor:
    """sum_k weights[k] * terms[k]. A weight of 0 multiplies its term's gradient by 0."""
    return sum((weights[k] * terms[k] for k in weights), start=torch.zeros(()))
