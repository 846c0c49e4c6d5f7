"""Environment seeds: each use of a game seed has a range of its own.

Game i of a set of environments opened with seed s is seeded s + i (the `Envs` contract), so a
use that opens k games at index j takes the seeds j .. j + k - 1 of its range. Ranges are offsets
from params.seed (plus correspondence.seed_offset for the learner's selection games) and never
overlap, so no game that trains, stops or selects anything is also a game that measures it:

| range          | first offset | what plays there |
|----------------|--------------|-----------------------------------------------------------------|
| source_train   | 0            | train_source's environments (a resumed run at + envs * update)   |
| source_stop    | 10,000,000   | the source's evaluations that may stop its learning early        |
| source_test    | 20,000,000   | the source's final score (source.eval_games games)               |
| memory_source  | 30,000,000   | M_S, Q_S's epsilon-greedy play on the source task                |
| memory_target  | 40,000,000   | M_T, random play on the target task                              |
| selection      | 50,000,000   | learn_correspondence's evaluations (+ update), which pick G_T    |
| test           | 60,000,000   | evaluate's games: transfer, random, no correspondence, Q_S       |
| finetune       | 70,000,000   | the fine-tuning arms' environments (a resumed run as above)      |
| illustration   | 80,000,000   | games played only for a picture (the report's GIF)               |

docs/evaluation.md has the same table.
"""

from __future__ import annotations

from dataclasses import dataclass

SPAN = 10_000_000  # seeds per range: more than the agent steps of any run (a resumed set starts at
#                    + envs * updates done, below the steps done)


@dataclass(frozen=True)
class SeedRange:
    """The seeds offset .. offset + size - 1 above a run's base seed, for one use."""

    name: str
    offset: int
    size: int = SPAN

    def seed(self, base: int, index: int = 0, count: int = 1) -> int:
        """The first of `count` consecutive seeds at `index` of this range above `base`."""
        if index < 0 or count < 1 or index + count > self.size:
            raise ValueError(f"seed range {self.name!r}: games {index}..{index + count - 1} do not fit "
                             f"its {self.size:,} seeds")
        return base + self.offset + index

    def seeds(self) -> range:
        """The offsets this range covers."""
        return range(self.offset, self.offset + self.size)


SOURCE_TRAIN = SeedRange("source_train", 0)
SOURCE_STOP = SeedRange("source_stop", 1 * SPAN)
SOURCE_TEST = SeedRange("source_test", 2 * SPAN)
MEMORY_SOURCE = SeedRange("memory_source", 3 * SPAN)
MEMORY_TARGET = SeedRange("memory_target", 4 * SPAN)
SELECTION = SeedRange("selection", 5 * SPAN)
TEST = SeedRange("test", 6 * SPAN)
FINETUNE = SeedRange("finetune", 7 * SPAN)
ILLUSTRATION = SeedRange("illustration", 8 * SPAN)

RANGES: tuple[SeedRange, ...] = (SOURCE_TRAIN, SOURCE_STOP, SOURCE_TEST, MEMORY_SOURCE, MEMORY_TARGET,
                                 SELECTION, TEST, FINETUNE, ILLUSTRATION)


def overlaps(ranges: tuple[SeedRange, ...] = RANGES) -> list[tuple[str, str]]:
    """The pairs of ranges that share a seed offset (none for RANGES)."""
    out = []
    for i, a in enumerate(ranges):
        for b in ranges[i + 1:]:
            if a.offset < b.offset + b.size and b.offset < a.offset + a.size:
                out.append((a.name, b.name))
    return out


def resumed(base: int, num_envs: int, start: int) -> int:
    """The first seed of the games a run resumed after `start` updates (or chunks) opens: the
    sets of a run resumed at different points never share a game, and stay below base + the
    agent steps done, inside the run's range."""
    return base + num_envs * start
