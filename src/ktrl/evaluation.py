"""Stage 5's measurement: the transferred policy against its baselines, over many games.

    transfer          argmax_a Q_S(G_T(s), a) on the target task
    random            uniform random actions on the target task (the floor)
    no_correspondence argmax_a Q_S(s, a) on the target task, frames as they are
    source            argmax_a Q_S(s, a) on the source task (the ceiling)

transfer_ratio = (transfer - random) / (source - random) is the paper's "percentage of knowledge
transferred". Every policy plays the same games (the same seeds), with the same epsilon.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.config import Params, TargetConfig
from ktrl.correspondence import transfer_policy
from ktrl.formats.registry import state_format
from ktrl.play import Policy, epsilon_greedy, greedy_policy, play_games, random_policy
from ktrl.progress import Progress
from ktrl.tables import cell, markdown

POLICIES = ("transfer", "random", "no_correspondence", "source")


def mean_ci95(scores: list[float]) -> tuple[float, float]:
    """The mean and the half-width of its 95% confidence interval (normal approximation)."""
    x = np.asarray(scores, dtype=np.float64)
    if len(x) < 2:
        return float(x.mean()), float("nan")
    return float(x.mean()), float(1.96 * x.std(ddof=1) / math.sqrt(len(x)))


def transfer_ratio(transfer: float, random: float, source: float) -> float:
    """(transfer - random) / (source - random); NaN when the source is no better than random."""
    gap = source - random
    return (transfer - random) / gap if gap > 0 else float("nan")


def _play(params: Params, target: TargetConfig | None, make_policy, seed: int,
          progress: Progress | None = None) -> list[float]:
    cfg = params.evaluate
    fmt = state_format(params.env)
    with fmt.open_envs(params.env, min(cfg.num_envs, cfg.games), seed, target) as envs:
        rng = np.random.default_rng(seed)
        return play_games(envs, make_policy(envs.n_actions, rng), cfg.games, progress)


def evaluate_policies(params: Params, q_net: nn.Module, g_t: nn.Module, device: torch.device,
                      seed: int, ckpt: Checkpointer | None = None) -> dict[str, list[float]]:
    """Scores of each of POLICIES over `evaluate.games` games. With `ckpt`, the scores of each
    finished policy are saved, and a killed run goes on with the next policy."""
    eps = params.evaluate.epsilon
    target = params.target
    q_net.eval()
    g_t.eval()

    def greedy(policy: Policy):
        return lambda n_actions, rng: epsilon_greedy(policy, eps, n_actions, rng)

    q_policy = greedy_policy(q_net, device)
    fmt = state_format(params.env)
    plays = {
        "transfer": (target, greedy(transfer_policy(q_net, g_t, device, fmt))),
        "random": (target, random_policy),
        "no_correspondence": (target, greedy(q_policy)),
        "source": (None, greedy(q_policy)),
    }
    scores: dict[str, list[float]] = (ckpt.load() if ckpt is not None else None) or {}
    if scores:
        print(f"resuming from checkpoint: {', '.join(scores)} already played", file=sys.stderr)
    for name in POLICIES:
        if name not in scores:
            task, make_policy = plays[name]
            progress = Progress(params.evaluate.games, "game", f"evaluate {name}")
            scores[name] = _play(params, task, make_policy, seed, progress)
            progress.close()
            if ckpt is not None:
                ckpt.save(scores)
    return scores


def zero_shot(params: Params, q_net: nn.Module, device: torch.device, seed: int,
              transforms: list[str]) -> dict[str, list[float]]:
    """Scores over `evaluate.games` games of Q_S on its own task ("source"), of random play there
    ("random"), and of Q_S on the target task of each spec in `transforms`, its states as they are:
    what the source agent keeps of a changed task with no correspondence at all."""
    eps = params.evaluate.epsilon
    q_net.eval()
    q_policy = greedy_policy(q_net, device)

    def greedy(n_actions: int, rng: np.random.Generator) -> Policy:
        return epsilon_greedy(q_policy, eps, n_actions, rng)

    plays = [("source", None, greedy), ("random", None, random_policy)]
    plays += [(spec, dataclasses.replace(params.target, transform=spec), greedy) for spec in transforms]
    scores = {}
    for name, target, make_policy in plays:
        progress = Progress(params.evaluate.games, "game", f"zero-shot {name}")
        scores[name] = _play(params, target, make_policy, seed, progress)
        progress.close()
    return scores


def zero_shot_table(scores: dict[str, list[float]]) -> str:
    """`zero_shot`'s scores as a markdown table: each one's mean ± 95% interval, its games, and its
    share of the gap from random play to Q_S on its own task."""
    source, random = (mean_ci95(scores[k])[0] for k in ("source", "random"))
    rows = []
    for name, games in scores.items():
        mean, ci = mean_ci95(games)
        rows.append([name, f"{cell(mean)} ± {cell(ci)}", str(len(games)),
                     cell(transfer_ratio(mean, random, source), 2)])
    header = ["Q_S plays", "score ± 95% CI", "games", "(score - random) / (source - random)"]
    return "\n".join(markdown(header, rows))


def _finite(x: float, digits: int) -> float | None:
    """JSON has no NaN: an undefined figure is null."""
    return round(x, digits) if math.isfinite(x) else None


def summarize(scores: dict[str, list[float]]) -> dict[str, Any]:
    """metrics/evaluate.json."""
    out: dict[str, Any] = {}
    for name in POLICIES:
        mean, ci = mean_ci95(scores[name])
        out[f"{name}_mean_reward"] = round(mean, 3)
        out[f"{name}_ci95"] = _finite(ci, 3)
    out["transfer_ratio"] = _finite(transfer_ratio(out["transfer_mean_reward"], out["random_mean_reward"],
                                                   out["source_mean_reward"]), 4)
    out["games"] = len(scores["transfer"])
    return out
