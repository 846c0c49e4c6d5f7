"""What the learners share around their updates: the restore of a checkpointed one, the loop of
its units of work (PQN's updates, DQN's chunks) with its checkpoints and stop rule, the result and
the end of a run."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import saved_on_interrupt
from ktrl.envs import Envs
from ktrl.progress import LearningLog


@dataclass
class TrainResult:
    """A trained Q-network and how it got there."""

    net: nn.Module
    log: LearningLog

    def phase_metrics(self) -> dict[str, float]:
        """Wall seconds spent inside the environments' steps (`env_seconds`, a correspondence's
        mapping included), choosing actions and recording them (`act_seconds`) and updating Q
        (`learn_seconds`), over the whole run, resumes included; and any other phase recorded
        (`eval_seconds`: the greedy evaluations of an EvalStop)."""
        base = ("env", "act", "learn")
        names = [*base, *(k for k in self.log.phase_seconds if k not in base)]
        return {f"{name}_seconds": round(self.log.phase_seconds.get(name, 0.0), 1) for name in names}


class PeriodicSave:
    """Calls `save` once `seconds` of the log's clock have passed since the last call, and after
    the last of `total` units of work."""

    def __init__(self, log: LearningLog, seconds: float, total: int, save: Callable[[], None]):
        self.log, self.seconds, self.total, self.save = log, seconds, total, save
        self.last = log.seconds

    def after(self, done: int) -> None:
        """`done` units of work are finished."""
        if self.log.seconds - self.last >= self.seconds or done == self.total:
            self.save()
            self.last = self.log.seconds


def restore_learner(saved: dict[str, Any], parts: dict[str, Any], log: LearningLog, rng: np.random.Generator,
                    gen: torch.Generator | None = None) -> None:
    """A checkpointed learner as it was: each of `parts` (networks and optimisers, saved under
    their names), its log and its random streams (`gen`: the torch one, where it has one)."""
    for name, part in parts.items():
        part.load_state_dict(saved[name])
    log.restore(saved["log"])
    rng.bit_generator.state = saved["rng"]
    if gen is not None:
        gen.set_state(saved["gen"])
    print(f"resuming from checkpoint at step {log.steps}", file=sys.stderr)


def run_units(units: Iterable[int], work: Callable[[int], None], stop: Stop, log: LearningLog,
              net: nn.Module, saver: PeriodicSave, save: Callable[[], None]) -> None:
    """`work(unit)` for each unit, `stop` asked before each (a checkpoint and the end where it is
    reached), `saver` after each; a Ctrl-C checkpoints first (`saved_on_interrupt`)."""
    with saved_on_interrupt(save):
        for unit in units:
            if stop.reached(log, net):
                save()
                break
            work(unit)
            saver.after(unit + 1)


class Stop(Protocol):
    """When a learner may end before its budget: asked between updates."""

    def log(self, total_steps: int, curve_every: int) -> LearningLog:
        """The learning log the rule reads."""
        ...

    def reached(self, log: LearningLog, net: nn.Module) -> bool:
        """Whether to stop now, with `net` as it is after the updates so far."""
        ...


@dataclass(frozen=True)
class EarlyStop:
    """Stop learning once the mean of the last 20 games has held `threshold` for `games` games in
    a row (checked between updates); games 0: never."""

    threshold: float = 0.0
    games: int = 0

    def log(self, total_steps: int, curve_every: int) -> LearningLog:
        """The learning log that counts the games held."""
        return LearningLog(total_steps, curve_every, hold=self.threshold if self.games else None)

    def reached(self, log: LearningLog, net: nn.Module) -> bool:
        return self.games > 0 and log.held >= self.games


NEVER = EarlyStop()


@dataclass(frozen=True)
class EvalStop:
    """Stop learning once a greedy evaluation scores `score`. While the mean of the last 20
    learning games is at least `gate` (a full window; None: `score`), and at most once every
    `every` agent steps, `evaluate(net)` plays its games (on seeds of its own, without drawing
    from the learner's random streams, so the run up to the stop is the run without it); the run
    stops when their mean reaches `score`. Every evaluation goes into `log.evals`, and so into the
    checkpoint."""

    every: int
    score: float
    evaluate: Callable[[nn.Module], list[float]]
    gate: float | None = None

    def log(self, total_steps: int, curve_every: int) -> LearningLog:
        return LearningLog(total_steps, curve_every)

    def reached(self, log: LearningLog, net: nn.Module) -> bool:
        window_full = len(log.recent) == log.recent.maxlen
        gate = self.score if self.gate is None else self.gate
        if not window_full or log.mean_recent() < gate:
            return False
        if log.evals and log.steps - log.evals[-1]["step"] < self.every:
            return False
        was_training = net.training
        with log.phase("eval"):
            scores = self.evaluate(net.eval())
        net.train(was_training)
        mean = sum(scores) / len(scores)
        log.evals.append({"step": log.steps, "score": round(mean, 3), "games": len(scores)})
        return mean >= self.score


def finish(envs: Envs, log: LearningLog, net: nn.Module) -> TrainResult:
    """Close the environments and the progress bar; the network in eval mode."""
    envs.close()
    log.close()
    return TrainResult(net.eval(), log)
