"""What a training loop reports: a progress bar with steps/s and recent reward, and the learning
curve written as plot data."""

from __future__ import annotations

import sys
import time
from collections import deque
from typing import Any

from tqdm import tqdm


def linear_schedule(start: float, end: float, duration: float, t: float) -> float:
    """start at t=0, end at t>=duration, linear in between."""
    return end + (start - end) * max(0.0, 1.0 - t / duration)


class LearningLog:
    """Recent game scores, curve points every `curve_every` steps, and a tqdm bar.

    `state()` / `restore()` carry it through a checkpoint; wall time adds up across resumes.
    """

    def __init__(self, total_steps: int, curve_every: int, window: int = 20):
        self.total_steps = total_steps
        self.curve_every = curve_every
        self.recent: deque[float] = deque(maxlen=window)
        self.curve: list[dict[str, Any]] = []
        self.games = 0
        self.steps = 0
        self._prior_seconds = 0.0
        self._start = time.monotonic()
        self._next_point = curve_every
        self._bar: tqdm | None = None

    @property
    def seconds(self) -> float:
        return self._prior_seconds + time.monotonic() - self._start

    def mean_recent(self) -> float:
        return sum(self.recent) / len(self.recent) if self.recent else float("nan")

    def start_bar(self) -> None:
        interactive = sys.stderr.isatty()
        self._bar = tqdm(total=self.total_steps, initial=self.steps, unit="step", unit_scale=True,
                         dynamic_ncols=True, mininterval=0.5 if interactive else 10.0,
                         file=sys.stderr, smoothing=0.1)

    def add_games(self, scores: list[float]) -> None:
        self.recent.extend(scores)
        self.games += len(scores)

    def advance(self, steps: int, **extra: float) -> None:
        self.steps += steps
        while self.steps >= self._next_point:
            self.curve.append({"step": self._next_point, "games": self.games,
                               "reward": round(self.mean_recent(), 3),
                               "seconds": round(self.seconds, 1),
                               **{k: round(v, 4) for k, v in extra.items()}})
            self._next_point += self.curve_every
        if self._bar is not None:
            self._bar.update(steps)
            self._bar.set_postfix(reward=f"{self.mean_recent():.1f}", games=self.games,
                                  **{k: f"{v:.3g}" for k, v in extra.items()}, refresh=False)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def state(self) -> dict[str, Any]:
        return {"recent": list(self.recent), "curve": list(self.curve), "games": self.games,
                "steps": self.steps, "seconds": self.seconds, "next_point": self._next_point}

    def restore(self, s: dict[str, Any]) -> None:
        self.recent.extend(s["recent"])
        self.curve = list(s["curve"])
        self.games, self.steps = s["games"], s["steps"]
        self._prior_seconds = s["seconds"]
        self._start = time.monotonic()
        self._next_point = s["next_point"]
