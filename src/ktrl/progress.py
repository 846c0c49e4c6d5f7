"""What a long loop reports: on a terminal a tqdm bar, in a log file plain lines with the rate and
the time left; and a training loop's learning curve written as plot data."""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TextIO

from tqdm import tqdm


def linear_schedule(start: float, end: float, duration: float, t: float) -> float:
    """start at t=0, end at t>=duration, linear in between."""
    return end + (start - end) * max(0.0, 1.0 - t / duration)


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    m, sec = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m{sec:02d}s" if h else f"{m}m{sec:02d}s"


class Progress:
    """Progress of `total` units of work. On a terminal: tqdm's bar. Elsewhere (a log file, a
    pipe): one line every `interval` seconds and one at the end, each complete with its newline,

        train_env_model: 1200/2810 batch (43%), 9.1 batch/s, 2m56s left, loss=0.0011
    """

    def __init__(self, total: int, unit: str = "step", desc: str = "", initial: int = 0,
                 interval: float = 10.0, file: TextIO | None = None):
        self.total, self.unit, self.desc, self.interval = total, unit, desc, interval
        self.file = file if file is not None else sys.stderr
        self.n = initial
        self.postfix: dict[str, str] = {}
        self._n0, self._t0 = initial, time.monotonic()
        self._last_line = self._t0
        self._printed = initial
        isatty = getattr(self.file, "isatty", None)
        self._bar = (tqdm(total=total, initial=initial, unit=unit, unit_scale=True, dynamic_ncols=True,
                          mininterval=0.5, file=self.file, smoothing=0.1, desc=desc or None)
                     if isatty is not None and isatty() else None)

    def update(self, n: int = 1, **postfix: Any) -> None:
        self.n += n
        self.postfix.update({k: (f"{v:.3g}" if isinstance(v, float) else str(v)) for k, v in postfix.items()})
        if self._bar is not None:
            self._bar.update(n)
            if postfix:
                self._bar.set_postfix(self.postfix, refresh=False)
            return
        now = time.monotonic()
        if now - self._last_line >= self.interval:
            self._line(now)

    def line(self) -> str:
        elapsed = time.monotonic() - self._t0
        rate = (self.n - self._n0) / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.n) / rate if rate > 0 else math.inf
        pct = 100.0 * self.n / self.total if self.total else 100.0
        text = (f"{self.desc + ': ' if self.desc else ''}{self.n}/{self.total} {self.unit} ({pct:.0f}%), "
                f"{rate:.3g} {self.unit}/s, {_clock(left)} left")
        return text + "".join(f", {k}={v}" for k, v in self.postfix.items())

    def _line(self, now: float) -> None:
        print(self.line(), file=self.file, flush=True)
        self._last_line, self._printed = now, self.n

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
        elif self._printed != self.n:
            self._line(time.monotonic())


class LearningLog:
    """Recent game scores, curve points every `curve_every` steps, and a tqdm bar.

    With `hold` (a score), `held` counts the games in a row after which the mean of the last
    `window` games (a full window) was at least `hold`. `phase(name)` adds the wall time of a block
    to `phase_seconds[name]` (where a learner's time goes: stepping the environments, acting,
    learning). `evals` holds the greedy evaluations made while learning, if a stop rule makes any.
    `state()` / `restore()` carry all of it through a checkpoint; wall time adds up across resumes.
    """

    def __init__(self, total_steps: int, curve_every: int, window: int = 20, hold: float | None = None):
        self.total_steps = total_steps
        self.curve_every = curve_every
        self.hold = hold
        self.held = 0
        self.recent: deque[float] = deque(maxlen=window)
        self.curve: list[dict[str, Any]] = []
        self.games = 0
        self.steps = 0
        self._prior_seconds = 0.0
        self._start = time.monotonic()
        self._next_point = curve_every
        self._bar: Progress | None = None
        self.phase_seconds: dict[str, float] = {}
        self.evals: list[dict[str, Any]] = []  # greedy evaluations while learning (training.EvalStop)

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Time the block as part of phase `name`."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.phase_seconds[name] = self.phase_seconds.get(name, 0.0) + time.perf_counter() - t0

    @property
    def seconds(self) -> float:
        return self._prior_seconds + time.monotonic() - self._start

    def mean_recent(self) -> float:
        return sum(self.recent) / len(self.recent) if self.recent else float("nan")

    def start_bar(self, desc: str = "") -> None:
        self._bar = Progress(self.total_steps, "step", desc, initial=self.steps)

    def add_games(self, scores: list[float]) -> None:
        for score in scores:
            self.recent.append(score)
            if self.hold is not None:
                full = len(self.recent) == self.recent.maxlen
                self.held = self.held + 1 if full and self.mean_recent() >= self.hold else 0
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
            self._bar.update(steps, reward=f"{self.mean_recent():.1f}", games=self.games,
                             **{k: f"{v:.3g}" for k, v in extra.items()})

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def state(self) -> dict[str, Any]:
        return {"recent": list(self.recent), "curve": list(self.curve), "games": self.games,
                "steps": self.steps, "seconds": self.seconds, "next_point": self._next_point,
                "held": self.held, "phases": dict(self.phase_seconds), "evals": list(self.evals)}

    def restore(self, s: dict[str, Any]) -> None:
        self.recent.extend(s["recent"])
        self.curve = list(s["curve"])
        self.games, self.steps = s["games"], s["steps"]
        self._prior_seconds = s["seconds"]
        self._start = time.monotonic()
        self._next_point = s["next_point"]
        self.held = s.get("held", 0)
        self.phase_seconds = dict(s.get("phases", {}))
        self.evals = list(s.get("evals", []))
