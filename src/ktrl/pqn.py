"""PQN: parallel Q-learning with Q(lambda) returns, LayerNorm and no replay memory or target
network (Gallici et al. 2024, "Simplifying Deep Temporal Difference Learning").

Each update plays `rollout_steps` steps in `num_envs` environments with an epsilon-greedy policy,
computes Q(lambda) returns from the Q-values seen while acting, and fits Q to them for `epochs`
passes of `minibatches` minibatches. Rewards are clipped to their sign for learning only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.config import EnvConfig, SourceConfig, TargetConfig
from ktrl.envs import EnvGroups, Envs, EpisodeTracker
from ktrl.formats.registry import state_format
from ktrl.losses import q_lambda_returns
from ktrl.progress import LearningLog, linear_schedule
from ktrl.runtime import Rngs, bf16_autocast
from ktrl.seeds import resumed
from ktrl.training import NEVER, PeriodicSave, Stop, TrainResult, finish, restore_learner, run_units


def _layout(x: torch.Tensor, channels_last: bool) -> torch.Tensor:
    """A batch of frames in the learner's memory layout (vector states pass unchanged)."""
    return x.contiguous(memory_format=torch.channels_last) if channels_last and x.dim() == 4 else x


def _q(net: nn.Module, obs: np.ndarray, device: torch.device, cfg: SourceConfig) -> torch.Tensor:
    """Q-values of a batch of states, without gradient, as float32 on the CPU."""
    with torch.no_grad(), bf16_autocast(device, cfg.bf16):
        return net(_layout(torch.from_numpy(obs).to(device), cfg.pqn.channels_last)).float().cpu()


@contextmanager
def _torch_threads(k: int) -> Iterator[None]:
    """torch's intra-op threads set to `k` inside the block."""
    before = torch.get_num_threads()
    if k != before:
        torch.set_num_threads(k)
    try:
        yield
    finally:
        if k != before:
            torch.set_num_threads(before)


def acting_threads(overlap: bool, emulator_threads: int) -> int:
    """torch's threads while acting: all of them, or, where one half of the environments steps
    while the other's actions are chosen, those the emulators leave free (at least one)."""
    threads = torch.get_num_threads()
    return max(1, threads - emulator_threads) if overlap else threads


@dataclass
class Rollout:
    """What `horizon` steps in `n` environments leave for an update, row t for step t."""

    obs: np.ndarray          # the observations acted on
    actions: np.ndarray
    reward: torch.Tensor     # clipped to its sign
    value: torch.Tensor      # max_a Q(s_t, a) of the states acted in; row `horizon`: the last state's
    terminated: torch.Tensor
    cut: torch.Tensor        # the game ended at this step (terminated or truncated)
    trunc_value: torch.Tensor  # max_a Q of the final state where a game was truncated, else 0

    @classmethod
    def empty(cls, horizon: int, n: int, obs: np.ndarray) -> Rollout:
        return cls(np.empty((horizon, n, *obs.shape[1:]), obs.dtype), np.empty((horizon, n), np.int64),
                   torch.empty(horizon, n), torch.empty(horizon + 1, n),
                   torch.empty(horizon, n, dtype=torch.bool), torch.empty(horizon, n, dtype=torch.bool),
                   torch.zeros(horizon, n))


def _learn(net: nn.Module, opt: torch.optim.Optimizer, ro: Rollout, last_obs: np.ndarray,
           cfg: SourceConfig, gen: torch.Generator, device: torch.device) -> float:
    """One PQN update on a finished rollout: Q(lambda) returns from the values seen while acting
    (the last row of `ro.value` filled here from `last_obs`), then `epochs` passes of
    `minibatches` minibatches fitting Q to them. Returns the last minibatch's loss."""
    p = cfg.pqn
    horizon, n = ro.actions.shape
    batch = n * horizon
    minibatch = max(1, batch // p.minibatches)
    ro.value[horizon] = _q(net, last_obs, device, cfg).max(1).values
    next_value = torch.where(ro.cut, ro.trunc_value, ro.value[1:])
    next_value = torch.where(ro.terminated, torch.zeros(()), next_value)
    returns = q_lambda_returns(ro.reward, next_value, ro.cut, p.gamma, p.td_lambda)

    net.train()
    flat_obs = torch.from_numpy(ro.obs.reshape(batch, *ro.obs.shape[2:]))
    flat_act = torch.from_numpy(ro.actions.reshape(batch))
    flat_ret = returns.reshape(batch)
    loss_val = float("nan")
    for _ in range(p.epochs):
        perm = torch.randperm(batch, generator=gen)
        for i in range(0, batch, minibatch):
            idx = perm[i:i + minibatch]
            # index_select, not flat_obs[idx]: the same rows without advanced indexing's slow copy
            with bf16_autocast(device, cfg.bf16):
                q = net(_layout(flat_obs.index_select(0, idx).to(device), p.channels_last))
            q_a = q.gather(1, flat_act.index_select(0, idx).to(device)[:, None]).squeeze(1)
            loss = 0.5 * (q_a - flat_ret.index_select(0, idx).to(device)).pow(2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), p.max_grad_norm)
            opt.step()
            loss_val = float(loss.detach())
    return loss_val


def train_pqn(cfg: SourceConfig, env_cfg: EnvConfig, seed: int, rngs: Rngs, device: torch.device,
              ckpt: Checkpointer, progress: bool = True, net: nn.Module | None = None,
              target_task: TargetConfig | None = None,
              wrap_envs: Callable[[Envs], Envs] | None = None, stop: Stop = NEVER) -> TrainResult:
    """Learn a Q-network on the task, or on `target_task` (the task seen through its transform):
    a new network of the state format's kind, or `net` (a pretrained one, to fine-tune; parameters
    that do not require grad stay fixed). `wrap_envs` may put a fixed map between the environments
    and the agent (a correspondence); `stop` may end it before total_steps."""
    p = cfg.pqn
    n, horizon = p.num_envs, p.rollout_steps
    batch = n * horizon
    num_updates = math.ceil(cfg.total_steps / batch)
    rng, gen = rngs
    fmt = state_format(env_cfg)
    probe = fmt.open_envs(env_cfg, 1, seed)
    n_actions, obs_shape = probe.n_actions, probe.obs_shape
    probe.close()
    net = (fmt.q_network(n_actions, obs_shape, cfg) if net is None else net).to(device)
    if p.channels_last:
        net = net.to(memory_format=torch.channels_last)
    optimizer = torch.optim.RAdam if p.optimizer == "radam" else torch.optim.Adam
    opt = optimizer([w for w in net.parameters() if w.requires_grad], lr=p.lr, eps=1e-5)
    log = stop.log(num_updates * batch, cfg.curve_every)
    saved = ckpt.load()
    if saved is not None:
        restore_learner(saved, {"net": net, "opt": opt}, log, rng, gen)
    done = [saved["update"] if saved is not None else 0]  # finished updates

    def open_group(size: int, group_seed: int) -> Envs:
        group = fmt.open_envs(env_cfg, size, group_seed, target_task)
        return group if wrap_envs is None else wrap_envs(group)

    # A resumed run plays new games: the emulators' state is not part of the checkpoint.
    envs = EnvGroups.open(open_group, n, resumed(seed, n, done[0]), 2 if p.overlap else 1)
    actor = Actor(net, rng, n, n_actions, device, cfg, log, acting_threads(len(envs.groups) > 1,
                                                                            env_cfg.num_threads))
    obs = [envs.reset()]
    if progress:
        log.start_bar()
    ro = Rollout.empty(horizon, n, obs[0])

    def save() -> None:  # the state after `done` finished updates
        ckpt.save({"net": net.state_dict(), "opt": opt.state_dict(), "log": log.state(),
                   "rng": rng.bit_generator.state, "gen": gen.get_state(), "update": done[0]})

    def update(u: int) -> None:
        eps = linear_schedule(p.eps_start, p.eps_end, p.eps_decay_fraction * cfg.total_steps, u * batch)
        for group in opt.param_groups:
            group["lr"] = p.lr * (1.0 - u / num_updates) if p.lr_decay else p.lr
        obs[0] = actor.rollout(envs, obs[0], ro, eps)
        with log.phase("learn"):
            loss = _learn(net, opt, ro, obs[0], cfg, gen, device)
        log.advance(batch, eps=eps, loss=loss)
        done[0] = u + 1

    run_units(range(done[0], num_updates), update, stop, log, net,
              PeriodicSave(log, cfg.checkpoint_seconds, num_updates, save), save)
    return finish(envs, log, net)


@dataclass
class Actor:
    """The epsilon-greedy policy of n environments, filling a rollout step by step."""

    net: nn.Module
    rng: np.random.Generator
    n: int
    n_actions: int
    device: torch.device
    cfg: SourceConfig
    log: LearningLog
    threads: int  # torch's threads while the environments step

    def __post_init__(self) -> None:
        self.explore, self.random_actions = np.zeros(self.n, bool), np.zeros(self.n, np.int64)
        self.tracker = EpisodeTracker(self.n)

    def rollout(self, envs: EnvGroups, obs: np.ndarray, ro: Rollout, eps: float) -> np.ndarray:
        """`ro` filled with one rollout from `obs` at exploration `eps`; returns the last states."""
        net, log, cfg, device = self.net, self.log, self.cfg, self.device
        net.eval()
        ro.trunc_value.zero_()

        def act(t: int, part: slice, seen: np.ndarray) -> np.ndarray:
            with log.phase("act"):
                if part.start == 0:  # step t's draws for all n, in one order however they step
                    self.explore[:] = self.rng.random(self.n) < eps
                    self.random_actions[:] = self.rng.integers(0, self.n_actions, self.n)
                q = _q(net, seen, device, cfg)
                actions = np.where(self.explore[part], self.random_actions[part], q.argmax(1).numpy())
                ro.obs[t, part], ro.actions[t, part], ro.value[t, part] = seen, actions, q.max(1).values
                return actions

        with _torch_threads(self.threads):
            for t, step in enumerate(envs.play(obs, ro.obs.shape[0], act, log.phase)):
                with log.phase("act"):
                    ro.reward[t] = torch.from_numpy(np.sign(step.reward))
                    ro.terminated[t] = torch.from_numpy(step.terminated)
                    ro.cut[t] = torch.from_numpy(step.terminated | step.truncated)
                    trunc_only = step.truncated & ~step.terminated
                    if trunc_only.any():
                        ro.trunc_value[t, torch.from_numpy(trunc_only)] = _q(
                            net, step.final_obs[trunc_only], device, cfg).max(1).values
                    log.add_games([ret for _, ret, _ in self.tracker.update(step.reward, ro.cut[t].numpy())])
                    obs = step.obs
        return obs
