"""DQN as in the paper's Algorithm 1: one environment, a replay memory of n_M transitions, an
epsilon-greedy behaviour policy, Huber loss on the one-step target of a target network that is
synchronised every n_U updates, RMSprop. Rewards are clipped to their sign for learning only."""

from __future__ import annotations

import copy
import math
import sys
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer, saved_on_interrupt
from ktrl.config import EnvConfig, SourceConfig, TargetConfig
from ktrl.envs import Envs, EpisodeTracker
from ktrl.formats.registry import state_format
from ktrl.losses import huber_loss, td_target
from ktrl.progress import linear_schedule
from ktrl.replay import ReplayMemory
from ktrl.runtime import Rngs, bf16_autocast
from ktrl.seeds import resumed
from ktrl.training import NEVER, PeriodicSave, Stop, TrainResult, finish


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
    envs = fmt.open_envs(env_cfg, 1, seed, target_task)
    n_actions, obs_shape = envs.n_actions, envs.obs_shape
    if wrap_envs is not None:
        envs = wrap_envs(envs)
    net = (fmt.q_network(n_actions, obs_shape, cfg) if net is None else net).to(device)
    target = copy.deepcopy(net).eval()
    opt = torch.optim.RMSprop([w for w in net.parameters() if w.requires_grad], lr=p.lr)
    memory = ReplayMemory(p.replay_size)
    log = stop.log(num_chunks * chunk, cfg.curve_every)
    start, updates = 0, 0
    saved = ckpt.load()
    if saved is not None:
        # The replay memory is not checkpointed (hundreds of MB): a resumed run refills it.
        net.load_state_dict(saved["net"])
        target.load_state_dict(saved["target"])
        opt.load_state_dict(saved["opt"])
        log.restore(saved["log"])
        rng.bit_generator.state = saved["rng"]
        start, updates = saved["chunk"], saved["updates"]
        print(f"resuming from checkpoint at step {log.steps}", file=sys.stderr)
        envs.close()
        envs = fmt.open_envs(env_cfg, 1, resumed(seed, 1, start), target_task)
        if wrap_envs is not None:
            envs = wrap_envs(envs)
    tracker = EpisodeTracker(1)
    obs = envs.reset()
    memory.start_game(obs[0])
    filled = 0
    if progress:
        log.start_bar()
    loss_val = float("nan")
    done = start

    def state() -> dict:  # the state after `done` finished chunks
        return copy.deepcopy({"net": net.state_dict(), "target": target.state_dict(), "opt": opt.state_dict(),
                              "log": log.state(), "rng": rng.bit_generator.state, "chunk": done,
                              "updates": updates})

    # What a checkpoint holds: the state at the end of the last finished chunk, also when a
    # Ctrl-C comes in the middle of one, so that the resumed run replays that chunk from it.
    boundary = state()

    def save() -> None:
        ckpt.save(boundary)

    saver = PeriodicSave(log, cfg.checkpoint_seconds, num_chunks, save)

    with saved_on_interrupt(save):
        for c in range(start, num_chunks):
            if stop.reached(log, net):
                save()
                break
            for _ in range(chunk):
                step_no = c * chunk + _
                eps = linear_schedule(p.eps_start, p.eps_end, p.eps_decay_steps, step_no)
                with log.phase("act"):
                    if rng.random() < eps:
                        action = int(rng.integers(0, n_actions))
                    else:
                        with torch.no_grad(), bf16_autocast(device, cfg.bf16):
                            action = int(net(torch.from_numpy(obs).to(device)).argmax(1)[0])
                with log.phase("env"):
                    step = envs.step(np.array([action]))
                with log.phase("act"):
                    game_over = bool(step.terminated[0] | step.truncated[0])
                    memory.add(action, float(np.sign(step.reward[0])),
                               step.final_obs[0] if game_over else step.obs[0], bool(step.terminated[0]))
                    filled += 1
                    log.add_games([ret for _, ret, _ in tracker.update(step.reward, np.array([game_over]))])
                    obs = step.obs
                    if game_over:
                        memory.start_game(obs[0])
                if filled >= p.learning_starts and step_no % p.train_every == 0:
                    with log.phase("learn"):
                        b = memory.sample(p.batch_size, rng)
                        with torch.no_grad(), bf16_autocast(device, cfg.bf16):
                            next_max = target(torch.from_numpy(b.next_obs).to(device)).max(1).values.float()
                        y = td_target(torch.from_numpy(b.reward).to(device), next_max,
                                      torch.from_numpy(b.terminated).to(device), p.gamma)
                        with bf16_autocast(device, cfg.bf16):
                            q = net(torch.from_numpy(b.obs).to(device))
                        q_a = q.gather(1, torch.from_numpy(b.action).to(device)[:, None]).squeeze(1)
                        loss = huber_loss(q_a, y)
                        opt.zero_grad(set_to_none=True)
                        loss.backward()
                        opt.step()
                        loss_val = float(loss.detach())
                        updates += 1
                        if updates % p.target_sync == 0:
                            target.load_state_dict(net.state_dict())
            log.advance(chunk, eps=eps, loss=loss_val)
            done = c + 1
            boundary = state()
            saver.after(done)
    return finish(envs, log, net)
