"""Step 5 of the method: keep learning on the target task, acting with Q_T = Q_S∘C, C fixed.

Three arms share one learner (the source agent's algorithm and settings, on the target task, on
the same budget and seed):
    transfer  Q_T(s) = Q_S(G_T(s)), G_T frozen: the agent sees G_T(s), Q_S's weights keep learning
    naive     Q_S fine-tuned on target frames as they are, no correspondence
    scratch   a new Q-network, the source agent's recipe, exploration from epsilon_start = 1
The pretrained arms start from a policy, so they explore with `finetune.eps_start` instead, and
learn at `finetune.lr_scale` times the source's rate (a fresh Adam at the full rate can knock a
good policy down in its first updates: docs/finetuning.md).
`steps_to_threshold` reads a learning curve: the first point where the mean score of the last 20
games reaches the threshold.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.config import Params, SourceConfig
from ktrl.dqn import train_dqn
from ktrl.envs import Envs, Step
from ktrl.formats.base import StateFormat
from ktrl.formats.registry import state_format
from ktrl.pqn import train_pqn
from ktrl.runtime import Rngs
from ktrl.training import EarlyStop, TrainResult
from ktrl.unit_range import to_unit

Arm = Literal["transfer", "naive", "scratch"]
ARMS: tuple[Arm, ...] = ("transfer", "naive", "scratch")


class MappedEnvs:
    """The target task seen through a fixed correspondence: the agent observes G(s), not s.

    Acting with Q on G(s) and learning Q from G(s) is learning Q_T = Q∘G with G fixed. G is applied
    once per observation (not again for every minibatch that replays it), in float32 outside any
    autocast, in eval mode, and its output is stored as the state format stores observations
    (frames as uint8: exact for the rotation generator, whose eval-mode output is the nearest
    input pixel; vector states as float32).
    """

    def __init__(self, envs: Envs, g: nn.Module, device: torch.device, fmt: StateFormat):
        self.envs, self.g, self.device, self.fmt = envs, g.eval(), device, fmt
        for w in self.g.parameters():
            w.requires_grad_(False)
        self.num_envs, self.n_actions, self.obs_shape = envs.num_envs, envs.n_actions, envs.obs_shape
        self.stream = fmt.stream_map(self.g, device)  # the observations of each step, in order

    def map(self, obs: np.ndarray, stream: bool = False) -> np.ndarray:
        with torch.no_grad(), torch.autocast(self.device.type, enabled=False):
            if stream:
                mapped = self.stream(obs)
            else:
                mapped = self.g(to_unit(torch.from_numpy(obs).to(self.device)))
        return self.fmt.encode(mapped)

    def reset(self) -> np.ndarray:
        return self.map(self.envs.reset(), stream=True)

    def step(self, actions: np.ndarray) -> Step:
        self.send(actions)
        return self.recv()

    def send(self, actions: np.ndarray) -> None:
        self.envs.send(actions)

    def recv(self) -> Step:
        s = self.envs.recv()
        obs = self.map(s.obs, stream=True)
        final = obs
        done = s.terminated | s.truncated
        if done.any():
            final = obs.copy()
            final[done] = self.map(s.final_obs[done])
        return Step(obs, s.reward, s.terminated, s.truncated, final)

    def close(self) -> None:
        self.envs.close()


def arm_settings(params: Params, arm: Arm) -> SourceConfig:
    """The source agent's settings with the fine-tuning budget; pretrained arms explore less and
    learn at lr_scale times the rate."""
    f = params.finetune
    cfg = dataclasses.replace(params.source, total_steps=f.total_steps, curve_every=f.curve_every,
                              checkpoint_seconds=f.checkpoint_seconds)
    if arm == "scratch":
        return cfg
    return dataclasses.replace(
        cfg, pqn=dataclasses.replace(cfg.pqn, eps_start=f.eps_start, lr=cfg.pqn.lr * f.lr_scale),
        dqn=dataclasses.replace(cfg.dqn, eps_start=f.eps_start, lr=cfg.dqn.lr * f.lr_scale))


def arm_start(arm: Arm, q_source: nn.Module | None, g_target: nn.Module | None, device: torch.device,
              fmt: StateFormat):
    """(the network an arm starts from, None for a new one; the map between environments and
    agent, None for none)."""
    if arm == "scratch":
        return None, None
    if q_source is None:
        raise ValueError(f"arm {arm!r} needs the source Q-network")
    if arm == "naive":
        return q_source, None
    if g_target is None:
        raise ValueError("arm 'transfer' needs the target generator G_T")
    return q_source, lambda envs: MappedEnvs(envs, g_target, device, fmt)


def finetune(params: Params, arm: Arm, seed: int, rngs: Rngs, device: torch.device, ckpt: Checkpointer,
             q_source: nn.Module | None = None, g_target: nn.Module | None = None,
             progress: bool = True) -> TrainResult:
    """Learn on the target task from the arm's starting network (environment seeds from `seed`,
    draws from `rngs`; every arm is given the same); the curve has games played."""
    cfg = arm_settings(params, arm)
    train = train_pqn if cfg.algo == "pqn" else train_dqn
    net, wrap = arm_start(arm, q_source, g_target, device, state_format(params.env))
    f = params.finetune
    return train(cfg, params.env, seed, rngs, device, ckpt, progress, net=net,
                 target_task=params.target, wrap_envs=wrap, stop=EarlyStop(f.threshold, f.stop_after_games))


def steps_to_threshold(curve: list[dict[str, Any]], threshold: float, window: int = 20) -> int | None:
    """The step of the first curve point whose last-`window`-games mean reaches `threshold`,
    counting only points with a full window of games; None if none does."""
    for point in curve:
        if point["games"] >= window and not math.isnan(point["reward"]) and point["reward"] >= threshold:
            return int(point["step"])
    return None


def compare_arms(curves: dict[str, list[dict[str, Any]]], threshold: float, budget: int,
                 window: int = 20) -> dict[str, Any]:
    """metrics/finetune.json: steps to threshold per arm and the training time saved by transfer.

    An arm that never reaches the threshold is censored at the budget; the reduction is then a
    bound, and `scratch_censored` says so. `last_step_*` is each arm's last curve point: the budget,
    or where `finetune.stop_after_games` stopped it; `final_window_reward_*` is the mean there.
    """
    steps = {arm: steps_to_threshold(curves[arm], threshold, window) for arm in ARMS}
    full = {arm: [p for p in curves[arm] if p["games"] >= window] for arm in ARMS}
    first = {arm: (full[arm][0]["reward"] if full[arm] else None) for arm in ARMS}
    last = {arm: (full[arm][-1]["reward"] if full[arm] else None) for arm in ARMS}
    t, s = steps["transfer"], steps["scratch"]
    reduction = None
    if t is not None:
        reduction = round(1.0 - t / (s if s is not None else budget), 4)
    by_step = {arm: {p["step"]: p["reward"] for p in full[arm]} for arm in ARMS}
    shared = sorted(set(by_step["transfer"]) & set(by_step["scratch"]))
    ahead = bool(shared) and all(by_step["transfer"][k] > by_step["scratch"][k] for k in shared)
    out: dict[str, Any] = {"threshold": threshold, "window_games": window, "budget_steps": budget}
    for arm in ARMS:
        out[f"steps_to_threshold_{arm}"] = steps[arm]
    out["training_time_reduction"] = reduction
    out["scratch_censored"] = s is None
    for arm in ARMS:
        out[f"first_window_reward_{arm}"] = first[arm]
    for arm in ARMS:
        out[f"final_window_reward_{arm}"] = last[arm]
    for arm in ARMS:
        out[f"last_step_{arm}"] = curves[arm][-1]["step"] if curves[arm] else None
    out["transfer_ahead_of_scratch_at_every_point"] = ahead
    return out
