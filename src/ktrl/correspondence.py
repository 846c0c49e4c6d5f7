"""The correspondence learner: an RL-specific CycleGAN between the source and target memories.

G_T maps target states into the source task, G_S the other way; D_S tells real source states from
G_T's outputs, D_T real target states from G_S's. Q_S and F_S are frozen (no parameter of theirs
changes) but differentiable, so L_Q and L_M reach the generators through them. Every `eval_every`
updates, argmax_a Q_S(G_T(s), a) plays the target task and the best G_T so far is kept.
"""

from __future__ import annotations

import copy
import itertools
import math
import sys
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer, saved_on_interrupt
from ktrl.config import CorrespondenceConfig, EnvConfig, Params, TargetConfig
from ktrl.formats.base import SearchedLayer, StateFormat
from ktrl.formats.registry import state_format
from ktrl.gan_losses import (
    GanMode,
    QLossMode,
    cycle_loss,
    feature_loss,
    gan_loss,
    mean_frame_distance,
    model_loss,
    q_loss,
    quantize,
    relative_model_loss,
    weighted_sum,
)
from ktrl.image_pool import ImagePool
from ktrl.play import Transitions, play_games
from ktrl.progress import LearningLog
from ktrl.q_views import PreciseQ
from ktrl.runtime import Rngs, bf16_autocast
from ktrl.seeds import SELECTION
from ktrl.training import PeriodicSave
from ktrl.unit_range import to_unit

TERMS = ("gan", "cyc", "q", "m", "f")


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


def make_models(cfg: CorrespondenceConfig, device: torch.device, fmt: StateFormat,
                obs_shape: tuple[int, ...]) -> Models:
    """G_S, G_T, D_S, D_T of the state format, built in that order (one RNG stream)."""
    g_s, g_t = fmt.generator(cfg, obs_shape), fmt.generator(cfg, obs_shape)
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

    weights: dict[str, float]  # gan (always 1), cyc, q, m (the paper's lambdas), f
    gan_mode: GanMode = "lsgan"
    cycle_change_weight: float = 0.0
    q_loss: QLossMode = "value"
    q_temperature: float = 1.0
    cycle_quantize: bool = False
    cycle_noise: float = 0.0
    disc_noise: float = 0.0

    @classmethod
    def of(cls, params: Params) -> LossSettings:
        c = params.correspondence
        return cls({"gan": 1.0, "cyc": params.lambda_cyc, "q": params.lambda_q, "m": params.lambda_m,
                    "f": c.feature_weight}, c.gan_mode, c.cycle_change_weight, c.q_loss, c.q_temperature,
                   c.cycle_quantize, c.cycle_noise, c.disc_noise)


def instance_noise(x: torch.Tensor, std: float, noise: torch.Generator | None) -> torch.Tensor:
    """A discriminator's input with Gaussian noise of `std` added (real and fake alike)."""
    if std == 0.0:
        return x
    return x.float() + std * torch.randn(x.shape, generator=noise, device=x.device)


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
    std = loss.disc_noise
    terms = {
        "gan": (gan_loss(models.d_s(instance_noise(fake_s, std, noise)), True, loss.gan_mode)
                + gan_loss(models.d_t(instance_noise(fake_t, std, noise)), True, loss.gan_mode)),
        "cyc": cycle_loss(real_s, rec_s, real_t, rec_t, loss.cycle_change_weight),
        "q": q_loss(q, real_s, rec_s, loss.q_loss, loss.q_temperature),
        "m": model_loss(env_model, fake_s, batch.action_t, models.g_t(batch.next_t)),
        # Q_S's features cost two more passes through its convolutions: only when weighed.
        "f": feature_loss(q.features, real_s, rec_s) if loss.weights.get("f", 0.0) > 0.0 else torch.zeros(()),
    }
    return terms, {"fake_s": fake_s, "fake_t": fake_t}


def discriminator_loss(d: nn.Module, real: torch.Tensor, fake: torch.Tensor, gan_mode: str,
                       noise_std: float = 0.0, noise: torch.Generator | None = None) -> torch.Tensor:
    """0.5 (L(D(real), real) + L(D(fake), fake)), fakes detached from their generator."""
    return 0.5 * (gan_loss(d(instance_noise(real, noise_std, noise)), True, gan_mode)
                  + gan_loss(d(instance_noise(fake.detach(), noise_std, noise)), False, gan_mode))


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
        std = loss.disc_noise
        loss_d = (discriminator_loss(models.d_s, batch.real_s, fake_s, loss.gan_mode, std, noise)
                  + discriminator_loss(models.d_t, batch.real_t, fake_t, loss.gan_mode, std, noise)).float()
    opt_d.zero_grad(set_to_none=True)
    loss_d.backward()
    opt_d.step()
    out = {k: float(v.detach()) for k, v in terms.items()}
    out["total"] = float(total.detach())
    out["d"] = float(loss_d.detach())
    return out


def transfer_policy(q_net: nn.Module, g_t: nn.Module, device: torch.device, fmt: StateFormat):
    """argmax_a Q_S(G_T(s), a) on raw target observations, every network in eval mode; G_T as the
    format maps a stream of steps (`StateFormat.stream_map`: a frame-wise generator maps each
    frame once). Call it once per step of the same environments."""
    mapped = fmt.stream_map(g_t, device)

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return q_net(mapped(obs)).argmax(1).cpu().numpy()

    return act


class TargetTask(NamedTuple):
    """The task G_T's policy plays: env.game seen through the target, and its state format."""

    env: EnvConfig
    target: TargetConfig
    fmt: StateFormat

    @classmethod
    def of(cls, params: Params) -> TargetTask:
        return cls(params.env, params.target, state_format(params.env))


def evaluate_transfer(q_net: nn.Module, g_t: nn.Module, task: TargetTask, games: int, num_envs: int,
                      seed: int, device: torch.device) -> list[float]:
    """Scores of argmax_a Q_S(G_T(s), a) over `games` games of the target task."""
    was_training = g_t.training
    g_t.eval()
    with task.fmt.open_envs(task.env, min(num_envs, games), seed, task.target) as envs:
        scores = play_games(envs, transfer_policy(q_net, g_t, device, task.fmt), games)
    g_t.train(was_training)
    return scores


def search_start(models: Models, fmt: StateFormat, batch: Batch, q: PreciseQ, env_model: nn.Module,
                 loss: LossSettings, candidates: int, rng: np.random.Generator,
                 noise: torch.Generator | None = None) -> list[float]:
    """Start the searched layers (angle, affine matrix, intensity map) where the RL terms are lowest,
    found from the data.

    The losses are not convex in these parameters (L_M on Pong has local minima at 0 and at the
    wrong quarter turn, and a basin of about +-15 degrees around the right one whose floor, where
    it scores below the wrong turn, is only about 4.7 degrees wide; a reflection is out of reach of
    gradient steps), so gradient descent from any single start can stall, and the candidates must
    lie closer together than that floor is wide. Each
    searched layer is set in turn to the candidates of each stage of its search (the rotation:
    `candidates` evenly spaced angles at a random offset); the one where the weighted RL terms
    (everything but the GAN, whose discriminators are untrained here) are lowest is kept: for G_T,
    L_M alone when lambda_m > 0 (the other terms are cycles); for a layer that can crop, zoom,
    shift or flatten the picture, L_M relative to the change of G_T's output
    (`relative_model_loss`) plus the distance of G_T's mean frame to M_S's
    (`mean_frame_distance`: the relative L_M alone preferred a further zoom-in to the inverse
    of a zoom). A generator of
    several searched layers first scores every combination of its layers' coarse candidates (for
    affine+intensity: 8 dihedral elements times rising or falling grey levels), then is searched
    twice over, each layer with the others at their best so far. With all RL weights 0 (the GAN
    baseline) nothing is searched. Returns the weighted loss of each candidate of G_T's first
    stage.
    """
    rl = {k: w for k, w in loss.weights.items() if k != "gan" and w > 0.0}  # the weighted RL terms
    if candidates <= 1 or not rl:
        return []
    offset = float(rng.uniform(0.0, 1.0))
    # The cycle terms (cyc, q, f) see only G_S∘G_T: any pair of inverse maps satisfies them, the
    # pair at G_S's starting map best, so G_T is scored on L_M alone where it is weighted.
    # G_S, searched next with G_T fixed, is scored on every RL term.
    scored = {"g_t": {"m": rl["m"]} if "m" in rl else rl, "g_s": rl}
    first: list[float] = []

    def score(weights: dict[str, float], relative: bool) -> float:
        if set(weights) == {"m"}:  # L_M alone: G_T's two passes and F_S, nothing else
            mapped = models.g_t(batch.real_t)
            if not relative:
                return float(weights["m"] * model_loss(env_model, mapped, batch.action_t,
                                                       models.g_t(batch.next_t)))
            m = relative_model_loss(env_model, mapped, batch.action_t, models.g_t(batch.next_t))
            return float(weights["m"] * (m + mean_frame_distance(mapped, batch.real_s)))
        terms, _ = generator_terms(models, batch, q, env_model, loss, noise)
        return float(sum(w * terms[k] for k, w in weights.items()))

    with fmt.searching(models.generators()), torch.no_grad():
        for name in ("g_t", "g_s"):
            layers = fmt.search_layers(getattr(models, name))
            # L_M does not see G_S: scored on it alone, every G_S candidate ties and the first is kept.
            ties = name == "g_s" and set(scored[name]) == {"m"}
            coarse = [layer for layer in layers if layer.coarse_candidates()]
            if len(coarse) > 1 and not ties:  # every combination of the layers' coarse candidates
                combos = list(itertools.product(*(layer.coarse_candidates() for layer in coarse)))
                losses = []
                for combo in combos:
                    for layer, v in zip(coarse, combo, strict=True):
                        layer.searched.copy_(v)
                    losses.append(score(scored[name], any(layer.relative_search for layer in coarse)))
                for layer, v in zip(coarse, combos[int(np.argmin(losses))], strict=True):
                    layer.searched.copy_(v)
                first = first or losses
            for _ in range(2 if len(layers) > 1 else 1):
                for layer in layers:
                    for stage in layer.search_stages(offset, candidates):
                        values = stage(layer.searched.detach().clone())
                        losses = []
                        for v in values if not ties else values[:1]:
                            layer.searched.copy_(v)
                            losses.append(score(scored[name], layer.relative_search))
                        layer.searched.copy_(values[int(np.argmin(losses))])
                        first = first or losses
    return first


@dataclass
class CorrespondenceOutcome:
    best_g_t: nn.Module
    metrics: dict[str, Any]
    eval_curve: list[dict[str, Any]]
    loss_curve: list[dict[str, Any]]
    strips: list[tuple[int, np.ndarray]] = field(default_factory=list)


@dataclass
class LearnerState:
    """What the learner carries from update to update besides the networks and optimisers."""

    step: int = 0
    best: float = -math.inf  # the best evaluation so far
    best_step: int = 0
    best_g_t: dict[str, torch.Tensor] | None = None  # G_T's weights at best_step
    eval_curve: list[dict[str, Any]] = field(default_factory=list)
    loss_curve: list[dict[str, Any]] = field(default_factory=list)
    strips: list[tuple[int, np.ndarray]] = field(default_factory=list)
    search: list[float] = field(default_factory=list)  # the search's loss of each first candidate
    done: bool = False  # an evaluation reached the stop score


def stop_score(cfg: CorrespondenceConfig, q_meta: dict[str, Any]) -> float | None:
    """The selection score at which learning is done: cfg.stop_fraction of Q_S's own test score
    (its file's eval_mean_reward); None (learn every step) when the fraction is 0, the file has no
    score, or Q_S scores 0 or less, where a fraction of its score says nothing."""
    score = q_meta.get("eval_mean_reward")
    if cfg.stop_fraction <= 0 or score is None or score <= 0:
        return None
    return cfg.stop_fraction * float(score)


def learn_correspondence(cfg: CorrespondenceConfig, loss: LossSettings, task: TargetTask, seed: int,
                         rngs: Rngs, q_net: nn.Module, env_model: nn.Module, mem_s: Transitions,
                         mem_t: Transitions, device: torch.device, ckpt: Checkpointer, progress: bool = True,
                         attrs_t: dict[str, Any] | None = None,
                         stop_score: float | None = None) -> CorrespondenceOutcome:
    """Learn G_T from the memories through the frozen Q_S and F_S, scoring it on `task` every
    cfg.eval_every updates; `attrs_t` (the target memory's attributes) lets vector states draw
    their pictures against the true target map. Batches, the image pools and the search draw
    from rngs.numpy, instance noise from rngs.torch (on `device`), the networks' initial
    weights from torch's global generator as the stage seeded it; evaluation games from `seed`.
    With `stop_score`, learning ends at the first evaluation whose games average at least that."""
    fmt = task.fmt
    rng, noise = rngs
    for frozen in (q_net, env_model):
        frozen.eval().requires_grad_(False)
    q = PreciseQ(q_net)
    fmt.fp32_output(env_model)
    models = make_models(cfg, device, fmt, mem_t.obs.shape[1:])
    fmt.prepare_generators(models.g_s, models.g_t, mem_s, mem_t)
    opts = make_optimizers(models, cfg)
    pools = (ImagePool(cfg.pool_size, rng), ImagePool(cfg.pool_size, rng))
    log = LearningLog(cfg.steps, cfg.log_every)
    picture = fmt.mapping_picture(mem_t, attrs_t or {}, device)
    state = LearnerState()
    saved = ckpt.load()
    if saved is not None:
        for name in ("g_s", "g_t", "d_s", "d_t"):
            getattr(models, name).load_state_dict(saved[name])
        for opt, s in zip(opts, saved["opts"], strict=True):
            opt.load_state_dict(s)
        pools[0].images, pools[1].images = saved["pools"]
        log.restore(saved["log"])
        rng.bit_generator.state = saved["rng"]
        noise.set_state(saved["noise"])
        state = LearnerState(**saved["state"])
        print(f"resuming from checkpoint at step {state.step}", file=sys.stderr)

    def evaluate(step: int) -> None:
        """Q_S(G_T(s)) plays cfg.eval_games games; the best G_T so far is kept."""
        rot = fmt.angle_layer(models.g_t)
        scores = evaluate_transfer(q_net, models.g_t, task, cfg.eval_games, cfg.eval_envs,
                                   SELECTION.seed(seed, step, cfg.eval_games), device)
        mean = float(np.mean(scores))
        log.add_games(scores)
        state.eval_curve.append({"step": step, "eval_reward": round(mean, 3),
                                 "seconds": round(log.seconds, 1), **({"angle": rot.degrees} if rot else {})})
        state.strips.append((step, picture(models.g_t)))
        state.done = stop_score is not None and mean >= stop_score
        if mean > state.best:
            state.best, state.best_step = mean, step
            state.best_g_t = {k: v.detach().clone() for k, v in models.g_t.state_dict().items()}

    if saved is None:
        search = sample_batch(mem_s, mem_t, cfg.search_batch, rng, device)
        state.search = search_start(models, fmt, search, q, env_model, loss, cfg.angle_candidates, rng,
                                    noise)
        if cfg.eval_at_start:
            evaluate(0)
    if progress:
        log.start_bar("learn_correspondence")
    for m in models.generators() + models.discriminators():
        m.train()
    sums = dict.fromkeys((*TERMS, "total", "d"), 0.0)
    count = 0

    def save() -> None:
        ckpt.save({**{n: getattr(models, n).state_dict() for n in ("g_s", "g_t", "d_s", "d_t")},
                   "opts": [o.state_dict() for o in opts], "pools": [pools[0].images, pools[1].images],
                   "log": log.state(), "rng": rng.bit_generator.state, "noise": noise.get_state(),
                   "state": dict(vars(state))})

    saver = PeriodicSave(log, cfg.checkpoint_seconds, cfg.steps, save)
    with saved_on_interrupt(save):
        while state.step < cfg.steps and not state.done:
            step = state.step
            factor = lr_factor(step, cfg.steps, cfg.decay_fraction)
            for opt in opts:
                for group in opt.param_groups:
                    group["lr"] = group["base_lr"] * factor
            out = update(models, opts, pools, sample_batch(mem_s, mem_t, cfg.batch_size, rng, device),
                         q, env_model, loss, cfg, noise)
            for k, v in out.items():
                sums[k] += v
            count += 1
            state.step = step = step + 1
            rot = fmt.angle_layer(models.g_t)
            extra = {"angle": rot.degrees} if rot is not None else {}
            if step % cfg.eval_every == 0 or step == cfg.steps:
                evaluate(step)
            if step % cfg.log_every == 0 or step == cfg.steps or state.done:
                state.loss_curve.append({"step": step, **{k: round(v / count, 6) for k, v in sums.items()},
                                         **({"angle_degrees": round(rot.degrees, 3)} if rot else {})})
                sums, count = dict.fromkeys(sums, 0.0), 0
            log.advance(1, total=out["total"], m=out["m"], **extra)
            saver.after(step)
            if state.done:
                save()
                break
    log.close()
    best = copy.deepcopy(models.g_t)
    best.load_state_dict(state.best_g_t)
    best.eval()
    final = state.loss_curve[-1] if state.loss_curve else dict.fromkeys((*TERMS, "d"))  # none: no update
    metrics = {  # measurements only: the params are in params.yaml and dvc.lock
        "best_eval_reward": round(state.best, 3),
        "best_step": state.best_step,
        "final_eval_reward": state.eval_curve[-1]["eval_reward"],
        "steps": state.step,
        "stopped_early": state.step < cfg.steps,
        "wall_seconds": round(log.seconds, 1),
        **{f"final_loss_{k}": final[k] for k in (*TERMS, "d")},
    }
    metrics.update(fmt.mapping_metrics(best, mem_t, attrs_t or {}, device))
    rot = fmt.angle_layer(best)
    if rot is not None:
        metrics["angle_degrees"] = round(rot.degrees, 3)
        metrics["angle_search_candidates"] = len(state.search)
    return CorrespondenceOutcome(best, metrics, state.eval_curve, state.loss_curve, state.strips)
