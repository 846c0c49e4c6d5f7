"""A uint8 replay memory that stores each frame once.

A stack of 4 frames shares 3 frames with the next one, so the memory keeps single frames in a ring
and each transition keeps only the ring index of the newest frame of its state: s_t is frames
[i-3 .. i] and s_t+1 is frames [i-2 .. i+1]. A game's first state writes its 4 frames, every later
step writes one, and the true final state of a game writes one more before the next game starts.
The frame ring is a little larger than the transition ring (games add 4 frames at their start);
a transition whose frames were overwritten is never sampled.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ReplaySample(NamedTuple):
    obs: np.ndarray  # (B,4,84,84) uint8
    action: np.ndarray  # (B,) int64
    reward: np.ndarray  # (B,) float32
    next_obs: np.ndarray  # (B,4,84,84) uint8
    terminated: np.ndarray  # (B,) bool


class ReplayMemory:
    """Ring of `capacity` transitions of one environment."""

    def __init__(self, capacity: int, frame_shape: tuple[int, int] = (84, 84), stack: int = 4):
        self.capacity = capacity
        self.stack = stack
        self.frame_capacity = capacity + capacity // 8 + 8 * stack
        self.frames = np.zeros((self.frame_capacity, *frame_shape), np.uint8)
        self.frame_index = np.zeros(capacity, np.int64)  # absolute index of s_t's newest frame
        self.action = np.zeros(capacity, np.int64)
        self.reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, bool)
        self.frames_written = 0
        self.size = 0
        self._next = 0
        self._head: int | None = None  # absolute index of the current state's newest frame

    def _write_frame(self, frame: np.ndarray) -> int:
        self.frames[self.frames_written % self.frame_capacity] = frame
        self.frames_written += 1
        return self.frames_written - 1

    def start_game(self, obs: np.ndarray) -> None:
        """Begin a game at state `obs` (stack, H, W)."""
        for frame in obs:
            self._head = self._write_frame(frame)

    def add(self, action: int, reward: float, next_obs: np.ndarray, terminated: bool) -> None:
        """Record the step from the current state; `next_obs` becomes the current state."""
        if self._head is None:
            raise RuntimeError("start_game must be called before add")
        i = self._next
        self.frame_index[i], self.action[i] = self._head, action
        self.reward[i], self.terminated[i] = reward, terminated
        self._head = self._write_frame(next_obs[-1])
        self._next = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def _stacks(self, newest: np.ndarray) -> np.ndarray:
        offsets = np.arange(-self.stack + 1, 1)
        return self.frames[(newest[:, None] + offsets[None, :]) % self.frame_capacity]

    def sample(self, batch: int, rng: np.random.Generator) -> ReplaySample:
        """Uniform sample of `batch` transitions whose frames are all still in the ring."""
        if self.size == 0:
            raise RuntimeError("cannot sample an empty replay memory")
        oldest_frame = self.frames_written - self.frame_capacity
        idx = rng.integers(0, self.size, batch)
        for _ in range(100):
            bad = self.frame_index[idx] - self.stack + 1 < oldest_frame
            if not bad.any():
                break
            idx[bad] = rng.integers(0, self.size, int(bad.sum()))
        newest = self.frame_index[idx]
        return ReplaySample(self._stacks(newest), self.action[idx], self.reward[idx],
                            self._stacks(newest + 1), self.terminated[idx])
