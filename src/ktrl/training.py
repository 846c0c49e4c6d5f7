"""What the learners of Q (PQN, DQN) share around their updates: the result, the periodic
checkpoint and the end of a run."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from torch import nn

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
        (`learn_seconds`), over the whole run, resumes included."""
        return {f"{name}_seconds": round(self.log.phase_seconds.get(name, 0.0), 1)
                for name in ("env", "act", "learn")}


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


@dataclass(frozen=True)
class EarlyStop:
    """Stop learning once the mean of the last 20 games has held `threshold` for `games` games in
    a row (checked between updates); games 0: never."""

    threshold: float = 0.0
    games: int = 0

    def log(self, total_steps: int, curve_every: int) -> LearningLog:
        """The learning log that counts the games held."""
        return LearningLog(total_steps, curve_every, hold=self.threshold if self.games else None)

    def reached(self, log: LearningLog) -> bool:
        return self.games > 0 and log.held >= self.games


NEVER = EarlyStop()


def finish(envs: Envs, log: LearningLog, net: nn.Module) -> TrainResult:
    """Close the environments and the progress bar; the network in eval mode."""
    envs.close()
    log.close()
    return TrainResult(net.eval(), log)
