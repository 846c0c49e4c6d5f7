"""Playing games: epsilon-greedy policies, evaluation over a number of games, and collection of
transitions for a memory."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch

from ktrl.envs import Envs, EpisodeTracker
from ktrl.progress import Progress
from ktrl.runtime import bf16_autocast

Policy = Callable[[np.ndarray], np.ndarray]
"""(N,*state) observations (frames (N,4,84,84) uint8, vectors (N,d) float32) -> (N,) int64 actions."""


def greedy_policy(q_net: torch.nn.Module, device: torch.device, bf16: bool = False) -> Policy:
    """argmax_a Q(s, a), the network in eval mode and without gradients."""
    q_net.eval()

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad(), bf16_autocast(device, bf16):
            q = q_net(torch.from_numpy(obs).to(device))
        return q.argmax(1).cpu().numpy()

    return act


def epsilon_greedy(policy: Policy, epsilon: float, n_actions: int, rng: np.random.Generator) -> Policy:
    """With probability epsilon a uniform random action, otherwise the policy's."""

    def act(obs: np.ndarray) -> np.ndarray:
        actions = policy(obs) if epsilon < 1.0 else np.zeros(len(obs), dtype=np.int64)
        explore = rng.random(len(obs)) < epsilon
        return np.where(explore, rng.integers(0, n_actions, len(obs)), actions).astype(np.int64)

    return act


def random_policy(n_actions: int, rng: np.random.Generator) -> Policy:
    return epsilon_greedy(lambda obs: np.zeros(len(obs), dtype=np.int64), 1.0, n_actions, rng)


def play_games(envs: Envs, policy: Policy, games: int, progress: Progress | None = None) -> list[float]:
    """Play exactly `games` games and return their scores.

    Each environment plays a fixed quota of games decided before play, so that short games are
    not over-represented (stopping at the first `games` to end would favour them).
    """
    quota = np.full(envs.num_envs, games // envs.num_envs)
    quota[: games % envs.num_envs] += 1
    scores: list[float] = []
    played = np.zeros(envs.num_envs, dtype=np.int64)
    tracker = EpisodeTracker(envs.num_envs)
    obs = envs.reset()
    while (played < quota).any():
        step = envs.step(policy(obs))
        obs = step.obs
        for i, ret, _ in tracker.update(step.reward, step.terminated | step.truncated):
            if played[i] < quota[i]:
                scores.append(ret)
                if progress is not None:
                    progress.update(1, mean=f"{np.mean(scores):.1f}")
            played[i] += 1
    return scores


class Transitions(NamedTuple):
    """A batch of transitions as numpy arrays, the memory's schema."""

    obs: np.ndarray  # (N,4,84,84) uint8 frames or (N,d) float32 vector states
    action: np.ndarray  # (N,) int64
    reward: np.ndarray  # (N,) float32
    next_obs: np.ndarray  # as obs
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool


def collect(envs: Envs, policy: Policy, n: int, progress: Progress | None = None
            ) -> tuple[Transitions, list[float]]:
    """Collect `n` transitions with the true next state at game ends; also return game scores."""
    obs = envs.reset()
    shape = (n, *obs.shape[1:])
    out = Transitions(np.empty(shape, obs.dtype), np.empty(n, np.int64), np.empty(n, np.float32),
                      np.empty(shape, obs.dtype), np.empty(n, bool), np.empty(n, bool))
    tracker = EpisodeTracker(envs.num_envs)
    scores: list[float] = []
    filled = 0
    while filled < n:
        actions = policy(obs)
        step = envs.step(actions)
        done = step.terminated | step.truncated
        next_obs = np.where(done.reshape(-1, *[1] * (obs.ndim - 1)), step.final_obs, step.obs)
        k = min(envs.num_envs, n - filled)
        sl = slice(filled, filled + k)
        out.obs[sl], out.action[sl], out.reward[sl] = obs[:k], actions[:k], step.reward[:k]
        out.next_obs[sl], out.terminated[sl], out.truncated[sl] = (
            next_obs[:k], step.terminated[:k], step.truncated[:k])
        filled += k
        scores += [ret for _, ret, _ in tracker.update(step.reward, done)]
        if progress is not None:
            progress.update(k, games=len(scores))
        obs = step.obs
    return out, scores
