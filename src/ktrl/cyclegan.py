"""The RL-specific CycleGAN: its four networks, its batches and its loss terms, one update.

G_T maps target states into the source task, G_S the other way; D_S tells real source states from
G_T's outputs, D_T real target states from G_S's. Q_S and F_S are frozen (no parameter of theirs
changes) but differentiable, so L_Q and L_M reach the generators through them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from ktrl.config import ConfigError, CorrespondenceConfig, Params
from ktrl.formats.base import SearchedLayer, StateFormat
from ktrl.gan_losses import (
    cycle_loss,
    feature_loss,
    gan_loss,
    identity_loss,
    model_loss,
    q_loss,
    quantize,
    weighted_sum,
)
from ktrl.image_pool import ImagePool
from ktrl.play import Transitions
from ktrl.q_views import PreciseQ
from ktrl.runtime import bf16_autocast
from ktrl.unit_range import to_unit

TERMS = ("gan", "cyc", "q", "m", "f")
# Terms that a run has only where weighed: its loss curve and metrics gain their column.
OPTIONAL_TERMS = ("id",)


@dataclass
class Models:
    g_s: nn.Module
    g_t: nn.Module
    d_s: nn.Module
    d_t: nn.Module

    def generators(self) -> list[nn.Module]:
        return [self.g_s, self.g_t]

    def discriminators(self) -> list[nn.Module]:
        return [self.d_s, self.d_t]


def with_dead_zone(g: nn.Module, kind: str, fmt: StateFormat, dead_zone: float) -> nn.Module:
    """Generator g of `kind` built again from its arch with `dead_zone` (0: none), as a file that
    holds one is loaded, with g's weights; the RNG stream is left as it was."""
    arch = {k: v for k, v in g.arch.items() if k not in ("kind", "dead_zone")}
    try:
        with torch.random.fork_rng(devices=[]):
            zoned = fmt.build_generator(kind, **arch, **({"dead_zone": dead_zone} if dead_zone else {}))
    except (TypeError, ValueError):
        raise ConfigError(f"correspondence.dead_zone: {dead_zone} applies to the change of generator "
                          f"resnet_skip, not {kind!r}; use 0") from None
    zoned.load_state_dict(g.state_dict())
    return zoned.train(g.training)


def with_coords(g: nn.Module, kind: str, fmt: StateFormat) -> nn.Module:
    """Generator g of `kind` built again from its arch with the coordinate planes (`coords`), its
    weights drawn next on the RNG stream."""
    arch = {k: v for k, v in g.arch.items() if k != "kind"}
    try:
        return fmt.build_generator(kind, **arch, coords=True).train(g.training)
    except (TypeError, ValueError):
        raise ConfigError(f"correspondence.coords: true applies to the frame generators resnet and "
                          f"resnet_skip, not {kind!r}; use false") from None


def _generator(cfg: CorrespondenceConfig, fmt: StateFormat, obs_shape: tuple[int, ...]) -> nn.Module:
    """The format's generator of cfg, with cfg.coords and cfg.dead_zone. Without coords: the weights
    and the RNG stream of the same generator without a dead zone."""
    g = fmt.generator(cfg, obs_shape)
    if cfg.coords:
        g = with_coords(g, cfg.generator, fmt)
    return with_dead_zone(g, cfg.generator, fmt, cfg.dead_zone) if cfg.dead_zone else g


def make_models(cfg: CorrespondenceConfig, device: torch.device, fmt: StateFormat,
                obs_shape: tuple[int, ...]) -> Models:
    """G_S, G_T, D_S, D_T of the state format, built in that order (one RNG stream)."""
    g_s, g_t = _generator(cfg, fmt, obs_shape), _generator(cfg, fmt, obs_shape)
    d_s, d_t = fmt.discriminator(cfg, obs_shape), fmt.discriminator(cfg, obs_shape)
    return Models(g_s.to(device), g_t.to(device), d_s.to(device), d_t.to(device))


def make_optimizers(models: Models, cfg: CorrespondenceConfig) -> tuple[torch.optim.Optimizer, ...]:
    """Adam for the generators (the searched layers' parameters with their own lr) and for the
    discriminators."""
    angles, weights = [], []
    for g in models.generators():
        searched = {id(m.searched) for m in g.modules() if isinstance(m, SearchedLayer)}
        for p in g.parameters():
            (angles if id(p) in searched else weights).append(p)
    groups = [{"params": weights, "lr": cfg.lr, "base_lr": cfg.lr}] if weights else []
    if angles:
        groups.append({"params": angles, "lr": cfg.rotation_lr, "base_lr": cfg.rotation_lr})
    opt_g = torch.optim.Adam(groups, betas=(cfg.beta1, cfg.beta2))
    d_params = [p for d in models.discriminators() for p in d.parameters()]
    opt_d = torch.optim.Adam([{"params": d_params, "lr": cfg.lr, "base_lr": cfg.lr}],
                             betas=(cfg.beta1, cfg.beta2))
    return opt_g, opt_d


def lr_factor(step: int, steps: int, decay_fraction: float) -> float:
    """Flat, then linear decay to 0 over the last `decay_fraction` of the steps."""
    decay_start = steps * (1.0 - decay_fraction)
    if step < decay_start or decay_fraction == 0.0:
        return 1.0
    return max(0.0, 1.0 - (step - decay_start) / max(1.0, steps - decay_start))


class Batch(NamedTuple):
    """One update's states, float32 in [0, 1] (vector states: their own units)."""

    real_s: torch.Tensor  # (B,...) source states from M_S
    real_t: torch.Tensor  # (B,...) target states s_t from M_T
    next_t: torch.Tensor  # (B,...) their successors s_t+1
    action_t: torch.Tensor  # (B,) int, the actions a_t taken between them


def sample_batch(mem_s: Transitions, mem_t: Transitions, size: int, rng: np.random.Generator,
                 device: torch.device) -> Batch:
    i = rng.integers(0, len(mem_s.action), size)
    j = rng.integers(0, len(mem_t.action), size)
    return Batch(real_s=to_unit(torch.from_numpy(mem_s.obs[i]).to(device)),
                 real_t=to_unit(torch.from_numpy(mem_t.obs[j]).to(device)),
                 next_t=to_unit(torch.from_numpy(mem_t.next_obs[j]).to(device)),
                 action_t=torch.from_numpy(mem_t.action[j]).to(device))


@dataclass(frozen=True)
class LossSettings:
    """Everything the loss terms take besides the networks and the batch."""

    weights: dict[str, float]  # gan (always 1), cyc, q, m (the paper's lambdas), f, id
    cycle_change_weight: float = 0.0
    cycle_quantize: bool = False
    cycle_noise: float = 0.0

    @classmethod
    def of(cls, params: Params) -> LossSettings:
        c = params.correspondence
        return cls({"gan": 1.0, "cyc": params.lambda_cyc, "q": params.lambda_q, "m": params.lambda_m,
                    "f": c.feature_weight, "id": c.identity_weight}, c.cycle_change_weight,
                   c.cycle_quantize, c.cycle_noise)


def generator_terms(models: Models, batch: Batch, q: PreciseQ, env_model: nn.Module,
                    loss: LossSettings, noise: torch.Generator | None = None
                    ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """The loss terms of the generators, and the states the discriminators need."""
    real_s, real_t = batch.real_s, batch.real_t
    fake_s = models.g_t(real_t)  # target states seen in the source task
    fake_t = models.g_s(real_s)
    if loss.cycle_quantize:
        back_t, back_s = quantize(fake_t, loss.cycle_noise, noise), quantize(fake_s, loss.cycle_noise, noise)
    else:
        back_t, back_s = fake_t, fake_s
    rec_s, rec_t = models.g_t(back_t), models.g_s(back_s)
    terms = {
        "gan": gan_loss(models.d_s(fake_s), True) + gan_loss(models.d_t(fake_t), True),
        "cyc": cycle_loss(real_s, rec_s, real_t, rec_t, loss.cycle_change_weight),
        "q": q_loss(q, real_s, rec_s),
        "m": model_loss(env_model, fake_s, batch.action_t, models.g_t(batch.next_t)),
        # Q_S's features cost two more passes through its convolutions: only when weighed.
        "f": feature_loss(q.features, real_s, rec_s) if loss.weights.get("f", 0.0) > 0.0 else torch.zeros(()),
    }
    if loss.weights.get("id", 0.0) > 0.0:  # two more generator passes: only when weighed
        terms["id"] = identity_loss(real_s, models.g_t(real_s), real_t, models.g_s(real_t),
                                    loss.cycle_change_weight)
    return terms, {"fake_s": fake_s, "fake_t": fake_t}


def discriminator_loss(d: nn.Module, real: torch.Tensor, fake: torch.Tensor) -> torch.Tensor:
    """0.5 (L(D(real), real) + L(D(fake), fake)), fakes detached from their generator."""
    return 0.5 * (gan_loss(d(real), True) + gan_loss(d(fake.detach()), False))


def update(models: Models, opts: tuple[torch.optim.Optimizer, ...], pools: tuple[ImagePool, ImagePool],
           batch: Batch, q: PreciseQ, env_model: nn.Module, loss: LossSettings,
           cfg: CorrespondenceConfig, noise: torch.Generator | None = None) -> dict[str, float]:
    """One generator step then one discriminator step; returns each term as a float."""
    opt_g, opt_d = opts
    for d in models.discriminators():
        d.requires_grad_(False)
    with bf16_autocast(batch.real_s.device, cfg.bf16):
        terms, fakes = generator_terms(models, batch, q, env_model, loss, noise)
        total = weighted_sum({k: v.float() for k, v in terms.items()}, loss.weights)
    opt_g.zero_grad(set_to_none=True)
    total.backward()
    opt_g.step()
    for d in models.discriminators():
        d.requires_grad_(True)
    with bf16_autocast(batch.real_s.device, cfg.bf16):
        fake_s, fake_t = pools[0].query(fakes["fake_s"]), pools[1].query(fakes["fake_t"])
        loss_d = (discriminator_loss(models.d_s, batch.real_s, fake_s)
                  + discriminator_loss(models.d_t, batch.real_t, fake_t)).float()
    opt_d.zero_grad(set_to_none=True)
    loss_d.backward()
    opt_d.step()
    out = {k: float(v.detach()) for k, v in terms.items()}
    out["total"] = float(total.detach())
    out["d"] = float(loss_d.detach())
    return out
