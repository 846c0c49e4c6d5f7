"""Scores that depend on the game: where params.yaml leaves one null, env.game gives it.

    source.stop_score   the greedy score that stops the source agent's learning early
    source.stop_gate    the mean of its last 20 learning games from which that is tried
    finetune.threshold  the mean of the last 20 games that counts as having learned the target

and the score axis of the report's figures of the game (None: matplotlib's own).

Pong's scores run from -21 to 21: 18 is a near-certain win, -5 (16 points or more against the
opponent's 21) a game learned. Breakout has no score that every seed reaches in the source's budget,
so its source learns for the whole budget; 30 counts as learned (clearing the first rows of bricks
and more; the random policy scores far below it). CartPole-v1's games end at 500: 475 is learned, and
its source learns for its whole budget.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

from ktrl.config import ConfigError, Params


class GameScores(NamedTuple):
    stop_score: float | None  # None: the source learns for its whole budget
    stop_gate: float | None
    threshold: float
    axis: tuple[float, float] | None


GAMES: dict[str, GameScores] = {
    "pong": GameScores(18.0, 18.0, -5.0, (-21.5, 21.5)),
    "breakout": GameScores(None, None, 30.0, None),
    "CartPole-v1": GameScores(None, None, 475.0, (0.0, 520.0)),
}


def score_axis(game: str) -> tuple[float, float] | None:
    """The score axis of a figure of `game` (None: of a game not in GAMES, or none of its own)."""
    scores = GAMES.get(game)
    return None if scores is None else scores.axis


def with_game_scores(params: Params, where: str = "params.yaml: ") -> Params:
    """`params` with every null score replaced by env.game's (a game's None stays: no early stop);
    a one-line error where a score is null and the game has none in GAMES."""
    src, fine = params.source, params.finetune
    if None not in (src.stop_score, src.stop_gate, fine.threshold):
        return params
    scores = GAMES.get(params.env.game)
    if scores is None:
        key = next(k for k, v in (("source.stop_score", src.stop_score), ("source.stop_gate", src.stop_gate),
                                  ("finetune.threshold", fine.threshold)) if v is None)
        raise ConfigError(f"{where}{key}: null, and env.game {params.env.game!r} has no score of its own "
                          f"(ktrl.games: {', '.join(GAMES)}); give a number")
    source = dataclasses.replace(
        src, stop_score=scores.stop_score if src.stop_score is None else src.stop_score,
        stop_gate=scores.stop_gate if src.stop_gate is None else src.stop_gate)
    threshold = scores.threshold if fine.threshold is None else fine.threshold
    finetune = dataclasses.replace(fine, threshold=threshold)
    return dataclasses.replace(params, source=source, finetune=finetune)
