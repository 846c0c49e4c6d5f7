"""What every state format's environments are: N environments stepped together, and the games
they finish."""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np


class Step(NamedTuple):
    """One step of N environments. `final_obs[i]` is the true next state where `done[i]`."""

    obs: np.ndarray  # (N,*state): frames (N,4,84,84) uint8, vectors (N,d) float32; after autoreset
    reward: np.ndarray  # (N,) float32, unclipped game score
    terminated: np.ndarray  # (N,) bool
    truncated: np.ndarray  # (N,) bool
    final_obs: np.ndarray  # as obs, meaningful where terminated | truncated


class Envs(Protocol):
    """N environments stepped together with same-step autoreset: the frame and vector tasks alike."""

    num_envs: int
    n_actions: int
    obs_shape: tuple[int, ...]

    def reset(self) -> np.ndarray: ...
    def step(self, actions: np.ndarray) -> Step: ...
    def close(self) -> None: ...


class EpisodeTracker:
    """Sums rewards per environment and hands back the returns of games that ended."""

    def __init__(self, num_envs: int):
        self._returns = np.zeros(num_envs, dtype=np.float64)
        self._lengths = np.zeros(num_envs, dtype=np.int64)

    def update(self, reward: np.ndarray, done: np.ndarray) -> list[tuple[int, float, int]]:
        """Add one step; return (env index, return, length) for each game that ended."""
        self._returns += reward
        self._lengths += 1
        ended = [(int(i), float(self._returns[i]), int(self._lengths[i])) for i in np.flatnonzero(done)]
        self._returns[done] = 0.0
        self._lengths[done] = 0
        return ended
