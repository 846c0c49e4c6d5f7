"""Stage 1's work: learn Q_S on the source task with the chosen algorithm, then measure it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from ktrl.checkpoint import Checkpointer
from ktrl.config import Params
from ktrl.dqn import train_dqn
from ktrl.formats.registry import state_format
from ktrl.play import epsilon_greedy, greedy_policy, play_games
from ktrl.pqn import train_pqn
from ktrl.runtime import Rngs
from ktrl.seeds import SOURCE_STOP, SOURCE_TEST, SOURCE_TRAIN
from ktrl.training import NEVER, EvalStop


@dataclass
class SourceOutcome:
    net: nn.Module
    metrics: dict[str, Any]
    curve: list[dict[str, Any]]


def evaluate_q(net: nn.Module, params: Params, games: int, epsilon: float, num_envs: int,
               seed: int, device: torch.device, bf16: bool = False) -> list[float]:
    """Scores of `games` games of the source task by argmax_a Q(s, a) with exploration `epsilon`."""
    rng = np.random.default_rng(seed)
    with state_format(params.env).open_envs(params.env, min(num_envs, games), seed) as envs:
        policy = epsilon_greedy(greedy_policy(net, device, bf16), epsilon, envs.n_actions, rng)
        return play_games(envs, policy, games)


def train_source(params: Params, rngs: Rngs, device: torch.device, ckpt: Checkpointer,
                 progress: bool = True) -> SourceOutcome:
    """Q_S learnt with params.source's algorithm (drawing from `rngs`; environment seeds from
    params.seed), then scored greedily on games that neither trained nor stopped it (ktrl.seeds)."""
    cfg = params.source
    train = train_pqn if cfg.algo == "pqn" else train_dqn
    stop = NEVER
    if cfg.stop_every > 0 and cfg.stop_score is not None:
        stop = EvalStop(cfg.stop_every, cfg.stop_score, lambda net: evaluate_q(
            net, params, cfg.stop_games, cfg.eval_epsilon, cfg.eval_envs, SOURCE_STOP.seed(params.seed),
            device, bf16=cfg.bf16), gate=cfg.stop_gate)
    result = train(cfg, params.env, SOURCE_TRAIN.seed(params.seed), rngs, device, ckpt, progress, stop=stop)
    train_seconds = result.log.seconds
    test_seed = SOURCE_TEST.seed(params.seed, 0, cfg.eval_games)
    scores = evaluate_q(result.net, params, cfg.eval_games, cfg.eval_epsilon, cfg.eval_envs,
                        test_seed, device, bf16=cfg.bf16)
    wall = result.log.seconds
    metrics = {  # measurements only: the params are in params.yaml and dvc.lock
        "eval_mean_reward": round(float(np.mean(scores)), 3),
        "eval_std_reward": round(float(np.std(scores)), 3),
        "eval_games": len(scores),
        "test_seed": test_seed,
        "env_steps": result.log.steps,
        "train_games": result.log.games,
        "train_seconds": round(train_seconds, 1),
        "wall_seconds": round(wall, 1),
        "steps_per_second": round(result.log.steps / max(train_seconds, 1e-9), 1),
        **result.phase_metrics(),
        "stopped_early": result.log.steps < cfg.total_steps,
        "stop_evaluations": result.log.evals,
    }
    return SourceOutcome(result.net, metrics, result.log.curve)
