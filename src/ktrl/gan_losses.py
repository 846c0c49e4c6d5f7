"""Pure loss functions of the RL-specific CycleGAN. Each returns a scalar tensor; callers weight
them and run backward(). Frames are float32 in [0, 1].

    L = L_GAN + lambda_cyc * L_cyc + lambda_q * L_Q + lambda_m * L_M
        (+ lambda_f * L_F + lambda_id * L_id, beyond the paper)

Every difference is taken in fp32, whatever dtype autocast gave its two sides: a bf16 Q value of
order 1 is resolved only to 0.004-0.008, and an error below half of that would have no gradient.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F


def gan_loss(logits: torch.Tensor, real: bool) -> torch.Tensor:
    """The least-squares GAN loss against an all-real or all-fake label, broadcast over every
    patch: mean (D(x) - y)^2, y in {1, 0}. The authors' code uses it; the paper writes the log
    loss, which no run here needed."""
    return F.mse_loss(logits, torch.full_like(logits, 1.0 if real else 0.0))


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
    real_s, rec_s, real_t, rec_t = real_s.float(), rec_s.float(), real_t.float(), rec_t.float()
    if change_weight == 0.0:
        return (rec_s - real_s).abs().mean() + (rec_t - real_t).abs().mean()
    return ((motion_weights(real_s, change_weight) * (rec_s - real_s).abs()).mean()
            + (motion_weights(real_t, change_weight) * (rec_t - real_t).abs()).mean())


def identity_loss(real_s: torch.Tensor, same_s: torch.Tensor, real_t: torch.Tensor,
                  same_t: torch.Tensor, change_weight: float = 0.0) -> torch.Tensor:
    """L_id = E|G_T(s_S) - s_S| + E|G_S(s_T) - s_T|: each generator leaves a state of its own output
    task as it is (CycleGAN's identity term, Zhu et al. 2017, beyond this paper), weighted at the
    moving pixels as L_cyc is. A G_T that dims the ball along with a distractor pays for it on the
    source states, where G_S cannot make up for it as it can in the cycle."""
    return cycle_loss(real_s, same_s, real_t, same_t, change_weight)


def q_loss(q_net: Callable[[torch.Tensor], torch.Tensor], real_s: torch.Tensor,
           rec_s: torch.Tensor) -> torch.Tensor:
    """L_Q = E_{s in M_S, all a} |Q_S(G_T(G_S(s)), a) - Q_S(s, a)|; Q_S(s) is a fixed target."""
    with torch.no_grad():
        q_real = q_net(real_s).float()
    return (q_net(rec_s).float() - q_real).abs().mean()


def feature_loss(features: Callable[[torch.Tensor], torch.Tensor], real_s: torch.Tensor,
                 rec_s: torch.Tensor) -> torch.Tensor:
    """L_F = E_{s in M_S} |phi(G_T(G_S(s))) - phi(s)|, phi = Q_S's features (what Q_S sees of a
    state, not its raw pixels: a 2-pixel ball weighs in phi as much as Q_S makes it weigh)."""
    with torch.no_grad():
        f_real = features(real_s).float()
    return (features(rec_s).float() - f_real).abs().mean()


def model_loss(env_model: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], mapped_t: torch.Tensor,
               action_t: torch.Tensor, mapped_next_t: torch.Tensor) -> torch.Tensor:
    """L_M = E_{(s_t, a_t, s_t+1) in M_T} |F_S(G_T(s_t), a_t) - G_T(s_t+1)| (identity action map)."""
    return (env_model(mapped_t, action_t).float() - mapped_next_t.float()).abs().mean()


def relative_model_loss(env_model: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
                        mapped_t: torch.Tensor, action_t: torch.Tensor, mapped_next_t: torch.Tensor
                        ) -> torch.Tensor:
    """L_M over the mean change of the newest frame, |G_T(s_t+1) - G_T(s_t)|: how much of what
    changes F_S fails to predict. A map that crops or flattens the picture lowers L_M by leaving
    less to predict; this ratio ranks it behind the map that keeps the picture (docs/structured.md)."""
    change = (mapped_next_t[:, -1].float() - mapped_t[:, -1].float()).abs().mean()
    return model_loss(env_model, mapped_t, action_t, mapped_next_t) / change.clamp_min(1e-8)


def mean_frame_distance(mapped_t: torch.Tensor, real_s: torch.Tensor) -> torch.Tensor:
    """|mean newest frame of G_T(s_t) - mean newest frame of M_S|, averaged over pixels: the first
    moment of the two picture distributions that the GAN compares, with no network to train. A
    map that crops, zooms or shifts the picture away from the source's layout moves the mean
    frame's borders and score; L_M alone cannot see that (it is about what changes, not where)."""
    return (mapped_t[:, -1].float().mean(0) - real_s[:, -1].float().mean(0)).abs().mean()


def quantize(x: torch.Tensor, noise: float = 0.0, generator: torch.Generator | None = None) -> torch.Tensor:
    """x in [0, 1] -> Gaussian noise of std `noise` added, clamped, rounded to the 256 levels of a
    uint8 frame; the gradient passes straight through (d out / d x = 1).

    Put between G_S and G_T in the cycle, it leaves no room for a message hidden in signals fainter
    than half a grey level: what the cycle carries must be visible in a frame."""
    y = x.float()
    if noise > 0.0:
        y = y + noise * torch.randn(y.shape, generator=generator, device=y.device, dtype=y.dtype)
    y = (y.clamp(0.0, 1.0) * 255.0).round() / 255.0
    return x.float() + (y - x.float()).detach()


def weighted_sum(terms: dict[str, torch.Tensor], weights: dict[str, float]) -> torch.Tensor:
    """sum_k weights[k] * terms[k] over the weighed terms present (an optional term is computed only
    where weighed). A weight of 0 multiplies its term's gradient by 0."""
    return sum((weights[k] * terms[k] for k in weights if k in terms), start=torch.zeros(()))
