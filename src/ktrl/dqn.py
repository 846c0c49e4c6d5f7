"""DQN as in the paper's Algorithm 1: one environment, a replay memory of n_M transitions, an
epsilon-greedy behaviour policy, Huber loss on the one-step target of a target network that is
synchronised every n_U updates, RMSprop. Rewards are clipped to their sign for learning only."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.config import DQNConfig, EnvConfig, SourceConfig, TargetConfig
from ktrl.envs import Envs, EpisodeTracker
from ktrl.formats.registry import state_format
from ktrl.losses import huber_loss, td_target
from ktrl.progress import LearningLog, linear_schedule
from ktrl.replay import ReplayMemory
from ktrl.runtime import Rngs, bf16_autocast
from ktrl.seeds import resumed
from ktrl.training import NEVER, PeriodicSave, Stop, TrainResult, finish, restore_learner, run_units


def train_dqn(cfg: SourceConfig, env_cfg: EnvConfig, seed: int, rngs: Rngs, device: torch.device,
              ckpt: Checkpointer, progress: bool = True, net: nn.Module | None = None,
              target_task: TargetConfig | None = None,
              wrap_envs: Callable[[Envs], Envs] | None = None, stop: Stop = NEVER) -> TrainResult:
    """Learn a Q-network on the game, or on `target_task` (the game seen through its transform):
    a new Q-network of the format, or `net` (a pretrained one, to fine-tune; parameters that do
    not require grad stay fixed). `wrap_envs` may put a fixed map between the environments and the agent (a
    correspondence); `stop` may end it before total_steps. Frames only: the replay memory stores each
    frame of a stack once."""
    p = cfg.dqn
    rng = rngs.numpy
    chunk = 1000  # agent steps between progress and checkpoint checks
    num_chunks = math.ceil(cfg.total_steps / chunk)
    fmt = state_format(env_cfg)

    def open_envs(env_seed: int) -> Envs:
        envs = fmt.open_envs(env_cfg, 1, env_seed, target_task)
        return envs if wrap_envs is None else wrap_envs(envs)

    with fmt.open_envs(env_cfg, 1, seed) as probe:
        n_actions, obs_shape = probe.n_actions, probe.obs_shape
    net = (fmt.q_network(n_actions, obs_shape, cfg) if net is None else net).to(device)
    target = copy.deepcopy(net).eval()
    opt = torch.optim.RMSprop([w for w in net.parameters() if w.requires_grad], lr=p.lr)
    log = stop.log(num_chunks * chunk, cfg.curve_every)
    saved = ckpt.load()
    if saved is not None:  # the replay memory is not checkpointed (hundreds of MB): it refills
        restore_learner(saved, {"net": net, "target": target, "opt": opt}, log, rng)
    learner = Learner(net, target, opt, ReplayMemory(p.replay_size), p, cfg.bf16, device, rng,
                      saved["updates"] if saved is not None else 0)
    done = [saved["chunk"] if saved is not None else 0]  # finished chunks
    envs = open_envs(resumed(seed, 1, done[0]))  # a resumed run plays new games
    player = Player(envs, learner, n_actions, log)
    if progress:
        log.start_bar()

    # What a checkpoint holds: the state at the end of the last finished chunk, also when a
    # Ctrl-C comes in the middle of one, so that the resumed run replays that chunk from it.
    boundary = [learner.checkpoint(log, done[0])]

    def save() -> None:
        ckpt.save(boundary[0])

    def play_chunk(c: int) -> None:
        eps = 1.0
        for step_no in range(c * chunk, (c + 1) * chunk):
            eps = linear_schedule(p.eps_start, p.eps_end, p.eps_decay_steps, step_no)
            player.step(eps)
            if player.filled >= p.learning_starts and step_no % p.train_every == 0:
                with log.phase("learn"):
                    learner.learn()
        log.advance(chunk, eps=eps, loss=learner.loss)
        done[0] = c + 1
        boundary[0] = learner.checkpoint(log, done[0])

    run_units(range(done[0], num_chunks), play_chunk, stop, log, net,
              PeriodicSave(log, cfg.checkpoint_seconds, num_chunks, save), save)
    return finish(envs, log, net)


@dataclass
class Learner:
    """DQN's updates: a minibatch of the replay memory, the target network's one-step target,
    Huber loss, RMSprop; the target network synchronised every target_sync updates."""

    net: nn.Module
    target: nn.Module
    opt: torch.optim.Optimizer
    memory: ReplayMemory
    p: DQNConfig
    bf16: bool
    device: torch.device
    rng: np.random.Generator
    updates: int = 0
    loss: float = float("nan")

    def checkpoint(self, log: LearningLog, chunks: int) -> dict[str, Any]:
        """A copy of the state after `chunks` finished chunks (the replay memory left out)."""
        return copy.deepcopy({"net": self.net.state_dict(), "target": self.target.state_dict(),
                              "opt": self.opt.state_dict(), "log": log.state(),
                              "rng": self.rng.bit_generator.state, "chunk": chunks, "updates": self.updates})

    def q(self, obs: np.ndarray) -> torch.Tensor:
        with torch.no_grad(), bf16_autocast(self.device, self.bf16):
            return self.net(torch.from_numpy(obs).to(self.device))

    def learn(self) -> None:
        p, device = self.p, self.device
        b = self.memory.sample(p.batch_size, self.rng)
        with torch.no_grad(), bf16_autocast(device, self.bf16):
            next_max = self.target(torch.from_numpy(b.next_obs).to(device)).max(1).values.float()
        y = td_target(torch.from_numpy(b.reward).to(device), next_max,
                      torch.from_numpy(b.terminated).to(device), p.gamma)
        with bf16_autocast(device, self.bf16):
            q = self.net(torch.from_numpy(b.obs).to(device))
        q_a = q.gather(1, torch.from_numpy(b.action).to(device)[:, None]).squeeze(1)
        loss = huber_loss(q_a, y)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        self.loss = float(loss.detach())
        self.updates += 1
        if self.updates % p.target_sync == 0:
            self.target.load_state_dict(self.net.state_dict())


class Player:
    """One environment played epsilon-greedily, each transition into the learner's replay memory."""

    def __init__(self, envs: Envs, learner: Learner, n_actions: int, log: LearningLog):
        self.envs, self.learner, self.n_actions, self.log = envs, learner, n_actions, log
        self.tracker = EpisodeTracker(1)
        self.obs = envs.reset()
        learner.memory.start_game(self.obs[0])
        self.filled = 0  # transitions added

    def step(self, eps: float) -> None:
        log, rng, memory = self.log, self.learner.rng, self.learner.memory
        with log.phase("act"):
            if rng.random() < eps:
                action = int(rng.integers(0, self.n_actions))
            else:
                action = int(self.learner.q(self.obs).argmax(1)[0])
        with log.phase("env"):
            step = self.envs.step(np.array([action]))
        with log.phase("act"):
            game_over = bool(step.terminated[0] | step.truncated[0])
            memory.add(action, float(np.sign(step.reward[0])),
                       step.final_obs[0] if game_over else step.obs[0], bool(step.terminated[0]))
            self.filled += 1
            log.add_games([ret for _, ret, _ in self.tracker.update(step.reward, np.array([game_over]))])
            self.obs = step.obs
            if game_over:
                memory.start_game(self.obs[0])
