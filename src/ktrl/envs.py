"""What every state format's environments are: N environments stepped together, groups of them
that step in turn, and the games they finish."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager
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
    """N environments stepped together with same-step autoreset: the frame and vector tasks alike.

    `step(a)` is `send(a)` then `recv()`; where the emulators run in threads of their own (ALE),
    `send` returns at once and the caller may work until `recv`. Game i of N environments opened
    with `seed` is seeded `seed + i`, so that environments `k..N-1` are the same games as N - k
    environments opened with `seed + k`."""

    num_envs: int
    n_actions: int
    obs_shape: tuple[int, ...]

    def reset(self) -> np.ndarray: ...
    def step(self, actions: np.ndarray) -> Step: ...
    def send(self, actions: np.ndarray) -> None: ...
    def recv(self) -> Step: ...
    def close(self) -> None: ...


def join_steps(steps: Sequence[Step]) -> Step:
    """The Steps of consecutive groups of environments as one Step of all of them."""
    if len(steps) == 1:
        return steps[0]
    return Step(*(np.concatenate(parts) for parts in zip(*steps, strict=True)))


Act = Callable[[int, slice, np.ndarray], np.ndarray]


class EnvGroups:
    """N environments as consecutive groups (each its own `Envs`, with its own emulator threads).

    As an `Envs` the groups step together. `play` steps them in turn, so that the actions of one
    group are chosen while the others step: on a CPU the policy's forward pass runs beside the
    emulators instead of after them. The games are those of one `Envs` of all N (the groups are
    opened with the seeds that make them the same games), so a run is the same run either way
    wherever the policy's values do not depend on how many states one call is given."""

    def __init__(self, groups: Sequence[Envs]):
        self.groups = list(groups)
        bounds = np.cumsum([0] + [g.num_envs for g in self.groups])
        self.parts = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self.num_envs = int(bounds[-1])
        self.n_actions, self.obs_shape = self.groups[0].n_actions, self.groups[0].obs_shape

    @classmethod
    def open(cls, open_envs: Callable[[int, int], Envs], num_envs: int, seed: int,
             groups: int) -> EnvGroups:
        """`groups` groups (at most `num_envs`, sizes differing by at most one) of what
        `open_envs(n, seed)` opens, with the seeds that make them the games of one `Envs`."""
        sizes = [len(part) for part in np.array_split(np.arange(num_envs), min(groups, num_envs))]
        starts = np.cumsum([0] + sizes[:-1])
        return cls([open_envs(size, seed + int(start)) for size, start in zip(sizes, starts, strict=True)])

    def reset(self) -> np.ndarray:
        return np.concatenate([g.reset() for g in self.groups])

    def send(self, actions: np.ndarray) -> None:
        for g, part in zip(self.groups, self.parts, strict=True):
            g.send(actions[part])

    def recv(self) -> Step:
        return join_steps([g.recv() for g in self.groups])

    def step(self, actions: np.ndarray) -> Step:
        self.send(actions)
        return self.recv()

    def play(self, obs: np.ndarray, steps: int, act: Act,
             phase: Callable[[str], AbstractContextManager[object]] = lambda name: contextlib.nullcontext()
             ) -> Iterator[Step]:
        """Yield the Steps of `steps` steps of all N environments from `obs`. `act(t, part, obs)`
        gives the actions of the environments `part` (a slice of the N) at step t from their
        observations; at each step it is called for the groups in order, each group's call while
        the other groups step. Step t is yielded before the last group's actions of step t + 1
        are chosen. `phase("env")` times the waits on the environments."""
        if steps < 1:
            return
        pending: list[Step | None] = [None] * len(self.groups)
        seen = [obs[part] for part in self.parts]
        for t in range(steps):
            for i, (g, part) in enumerate(zip(self.groups, self.parts, strict=True)):
                if t > 0:
                    with phase("env"):
                        pending[i] = g.recv()
                    seen[i] = pending[i].obs
                    if i == len(self.groups) - 1:
                        yield join_steps(pending)
                actions = act(t, part, seen[i])
                with phase("env"):
                    g.send(actions)
        with phase("env"):
            pending = [g.recv() for g in self.groups]
        yield join_steps(pending)

    def close(self) -> None:
        for g in self.groups:
            g.close()

    def __enter__(self) -> EnvGroups:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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
