"""The correspondence learner: the RL-specific CycleGAN (`cyclegan`) between the source and
target memories, started where the searched layers score best (`start_search`). Every
`eval_every` updates, argmax_a Q_S(G_T(s), a) plays the target task and the best G_T so far is
kept; learning stops once that play reaches the stop score.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer, saved_on_interrupt
from ktrl.config import CorrespondenceConfig, EnvConfig, Params, TargetConfig
from ktrl.cyclegan import (
    OPTIONAL_TERMS,
    TERMS,
    LossSettings,
    Models,
    lr_factor,
    make_models,
    make_optimizers,
    sample_batch,
    update,
)
from ktrl.envs import EnvGroups
from ktrl.formats.base import StateFormat
from ktrl.formats.registry import state_format
from ktrl.image_pool import ImagePool
from ktrl.play import Transitions, epsilon_greedy, play_games
from ktrl.progress import LearningLog
from ktrl.q_views import PreciseQ
from ktrl.runtime import Rngs
from ktrl.seeds import SELECTION
from ktrl.start_search import search_start
from ktrl.training import PeriodicSave, restore_learner
from ktrl.weight_average import average_start, average_step, with_weights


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
                      seed: int, device: torch.device, starts: list[int] | None = None,
                      epsilon: float = 0.0) -> list[float]:
    """Scores of argmax_a Q_S(G_T(s), a) over `games` games of the target task; with `starts`
    (`StateFormat.start_seeds`), one game from each of those seeds instead, all in parallel; with
    `epsilon`, a random action that often (drawn from a generator seeded with `seed`)."""
    was_training = g_t.training
    g_t.eval()
    if starts:
        envs = EnvGroups([task.fmt.open_envs(task.env, 1, s, task.target) for s in starts])
        games = len(starts)
    else:
        envs = task.fmt.open_envs(task.env, min(num_envs, games), seed, task.target)
    with envs:
        policy = transfer_policy(q_net, g_t, device, task.fmt)
        if epsilon > 0:
            policy = epsilon_greedy(policy, epsilon, envs.n_actions, np.random.default_rng(seed))
        scores = play_games(envs, policy, games)
    g_t.train(was_training)
    return scores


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
    average_g_t: dict[str, torch.Tensor] | None = None  # with cfg.weight_average: G_T's average weights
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


@dataclass
class Learner:
    """The parts of one correspondence run: the CycleGAN's networks and optimisers, the frozen Q_S
    and F_S, the memories, the random streams and the state it carries from update to update."""

    cfg: CorrespondenceConfig
    loss: LossSettings
    task: TargetTask
    seed: int
    models: Models
    opts: tuple[torch.optim.Optimizer, ...]
    pools: tuple[ImagePool, ImagePool]
    q_net: nn.Module
    q: PreciseQ
    env_model: nn.Module
    mem_s: Transitions
    mem_t: Transitions
    device: torch.device
    rng: np.random.Generator
    noise: torch.Generator
    log: LearningLog
    picture: Callable[[nn.Module], np.ndarray]
    stop_score: float | None
    starts: list[int] | None = None  # the seeds of the selection games with cfg.eval_starts
    state: LearnerState = field(default_factory=LearnerState)

    def checkpoint(self) -> dict[str, Any]:
        """Everything a resumed run needs to go on as this one would."""
        opt_g, opt_d = self.opts
        return {**{n: getattr(self.models, n).state_dict() for n in ("g_s", "g_t", "d_s", "d_t")},
                "opt_g": opt_g.state_dict(), "opt_d": opt_d.state_dict(),
                "pools": [self.pools[0].images, self.pools[1].images], "log": self.log.state(),
                "rng": self.rng.bit_generator.state, "gen": self.noise.get_state(),
                "state": dict(vars(self.state))}

    def restore(self, saved: dict[str, Any]) -> None:
        opt_g, opt_d = self.opts
        restore_learner(saved, {**{n: getattr(self.models, n) for n in ("g_s", "g_t", "d_s", "d_t")},
                                "opt_g": opt_g, "opt_d": opt_d}, self.log, self.rng, self.noise)
        self.pools[0].images, self.pools[1].images = saved["pools"]
        self.state = LearnerState(**saved["state"])

    def search(self) -> None:
        """The searched start, then (with eval_at_start) its evaluation as update 0."""
        batch = sample_batch(self.mem_s, self.mem_t, self.cfg.search_batch, self.rng, self.device)
        self.state.search = search_start(self.models, self.task.fmt, batch, self.q, self.env_model, self.loss,
                                         self.cfg.angle_candidates, self.rng, self.noise)
        if self.cfg.eval_at_start:
            self.evaluate(0)

    def played_g_t(self) -> nn.Module:
        """The G_T that plays and is kept: the learnt one, or with cfg.weight_average the average of
        its weights."""
        g_t, average = self.models.g_t, self.state.average_g_t
        return g_t if self.cfg.weight_average <= 0 or average is None else with_weights(g_t, average)

    def evaluate(self, step: int) -> None:
        """Q_S(G_T(s)) plays cfg.eval_games selection games (with cfg.eval_starts, the same game from
        each start at every evaluation); the best G_T so far is kept."""
        cfg, state, g_t = self.cfg, self.state, self.played_g_t()
        rot = self.task.fmt.angle_layer(g_t)
        scores = evaluate_transfer(self.q_net, g_t, self.task, cfg.eval_games, cfg.eval_envs,
                                   SELECTION.seed(self.seed, step, cfg.eval_games), self.device, self.starts,
                                   cfg.eval_epsilon)
        mean = float(np.mean(scores))
        self.log.add_games(scores)
        point = {"step": step, "eval_reward": round(mean, 3), "seconds": round(self.log.seconds, 1)}
        state.eval_curve.append({**point, **({"angle": rot.degrees} if rot else {})})
        state.strips.append((step, self.picture(g_t)))
        state.done = self.stop_score is not None and mean >= self.stop_score
        if mean > state.best:
            state.best, state.best_step = mean, step
            state.best_g_t = {k: v.detach().clone() for k, v in g_t.state_dict().items()}

    def update(self) -> dict[str, float]:
        """One update at the step's learning rate; returns each term."""
        cfg = self.cfg
        factor = lr_factor(self.state.step, cfg.steps, cfg.decay_fraction)
        for opt in self.opts:
            for group in opt.param_groups:
                group["lr"] = group["base_lr"] * factor
        batch = sample_batch(self.mem_s, self.mem_t, cfg.batch_size, self.rng, self.device)
        out = update(self.models, self.opts, self.pools, batch, self.q, self.env_model, self.loss, cfg,
                     self.noise)
        if cfg.weight_average > 0:
            if self.state.average_g_t is None:
                self.state.average_g_t = average_start(self.models.g_t)
            else:
                average_step(self.state.average_g_t, self.models.g_t, cfg.weight_average)
        self.state.step += 1
        return out


def _learner(cfg: CorrespondenceConfig, loss: LossSettings, task: TargetTask, seed: int, rngs: Rngs,
             q_net: nn.Module, env_model: nn.Module, mem_s: Transitions, mem_t: Transitions,
             device: torch.device, attrs_t: dict[str, Any], stop_score: float | None) -> Learner:
    """The parts of a run, built in the order the random streams expect (G_S, G_T, D_S, D_T, pools)."""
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
    starts = fmt.start_seeds(task.env, SELECTION.seed(seed), task.target) if cfg.eval_starts else None
    return Learner(cfg, loss, task, seed, models, opts, pools, q_net, q, env_model, mem_s, mem_t, device,
                   rng, noise, LearningLog(cfg.steps, cfg.log_every),
                   fmt.mapping_picture(mem_t, attrs_t, device), stop_score, starts)


def learn_correspondence(cfg: CorrespondenceConfig, loss: LossSettings, task: TargetTask, seed: int,
                         rngs: Rngs, q_net: nn.Module, env_model: nn.Module, mem_s: Transitions,
                         mem_t: Transitions, device: torch.device, ckpt: Checkpointer, progress: bool = True,
                         attrs_t: dict[str, Any] | None = None,
                         stop_score: float | None = None) -> CorrespondenceOutcome:
    """Learn G_T from the memories through the frozen Q_S and F_S, scoring it on `task` every
    cfg.eval_every updates; `attrs_t` (the target memory's attributes) lets vector states draw
    their pictures against the true target map. Batches, the image pools and the search draw
    from rngs.numpy, the noise of a quantised cycle from rngs.torch (on `device`), the networks' initial
    weights from torch's global generator as the stage seeded it; evaluation games from `seed`.
    With `stop_score`, learning ends at the first evaluation whose games average at least that."""
    run = _learner(cfg, loss, task, seed, rngs, q_net, env_model, mem_s, mem_t, device, attrs_t or {},
                   stop_score)
    saved = ckpt.load()
    if saved is not None:
        run.restore(saved)
    else:
        run.search()
    if progress:
        run.log.start_bar("learn_correspondence")
    for m in run.models.generators() + run.models.discriminators():
        m.train()
    sums, count = dict.fromkeys((*TERMS, "total", "d"), 0.0), 0

    def save() -> None:
        ckpt.save(run.checkpoint())

    saver = PeriodicSave(run.log, cfg.checkpoint_seconds, cfg.steps, save)
    with saved_on_interrupt(save):
        while run.state.step < cfg.steps and not run.state.done:
            out = run.update()
            for k, v in out.items():
                sums[k] = sums.get(k, 0.0) + v
            count += 1
            step = run.state.step
            rot = task.fmt.angle_layer(run.models.g_t)
            if step % cfg.eval_every == 0 or step == cfg.steps:
                run.evaluate(step)
            if step % cfg.log_every == 0 or step == cfg.steps or run.state.done:
                means = {k: round(v / count, 6) for k, v in sums.items()}
                run.state.loss_curve.append({"step": step, **means,
                                             **({"angle_degrees": round(rot.degrees, 3)} if rot else {})})
                sums, count = dict.fromkeys(sums, 0.0), 0
            run.log.advance(1, total=out["total"], m=out["m"], **({"angle": rot.degrees} if rot else {}))
            saver.after(step)
            if run.state.done:
                save()
    run.log.close()
    return _outcome(run, attrs_t or {})


def _outcome(run: Learner, attrs_t: dict[str, Any]) -> CorrespondenceOutcome:
    """The best G_T and what the run measured (the params are in params.yaml and dvc.lock)."""
    state, fmt = run.state, run.task.fmt
    best = copy.deepcopy(run.models.g_t)
    best.load_state_dict(state.best_g_t)
    best.eval()
    final = state.loss_curve[-1] if state.loss_curve else dict.fromkeys((*TERMS, "d"))  # none: no update
    metrics = {
        "best_eval_reward": round(state.best, 3),
        "best_step": state.best_step,
        "final_eval_reward": state.eval_curve[-1]["eval_reward"],
        "steps": state.step,
        "stopped_early": state.step < run.cfg.steps,
        "wall_seconds": round(run.log.seconds, 1),
        **{f"final_loss_{k}": final[k] for k in (*TERMS, "d")},
        **{f"final_loss_{k}": final[k] for k in OPTIONAL_TERMS if k in final},
    }
    metrics.update(fmt.mapping_metrics(best, run.mem_t, attrs_t, run.device))
    rot = fmt.angle_layer(best)
    if rot is not None:
        metrics["angle_degrees"] = round(rot.degrees, 3)
        metrics["angle_search_candidates"] = len(state.search)
    return CorrespondenceOutcome(best, metrics, state.eval_curve, state.loss_curve, state.strips)
