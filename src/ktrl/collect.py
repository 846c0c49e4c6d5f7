"""Stage 2's work: fill an experience memory by playing a policy on the source or target task."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from ktrl.config import Params
from ktrl.formats.registry import check_model_fits, load_qnetwork, state_format
from ktrl.play import Transitions, collect, epsilon_greedy, greedy_policy, random_policy
from ktrl.progress import Progress
from ktrl.seeds import MEMORY_SOURCE, MEMORY_TARGET

Role = Literal["source", "target"]


SEED_OFFSET: dict[str, int] = {"source": 1, "target": 2}  # a memory's generators: params.seed + this


def collect_memory(params: Params, role: Role, rng: np.random.Generator, device: torch.device,
                   model: str | Path | None = None) -> tuple[Transitions, dict[str, Any], list[float]]:
    """M_S: Q_S's epsilon-greedy policy on the source task. M_T: the uniform random policy on
    the target task, independent of Q_S. Returns the transitions, the store's attributes and the
    scores of the games that ended while collecting."""
    cfg = params.memory
    transform = "identity" if role == "source" else params.target.transform
    env_seed = (MEMORY_SOURCE if role == "source" else MEMORY_TARGET).seed(params.seed, 0, cfg.num_envs)
    fmt = state_format(params.env)
    target = None if role == "source" else params.target
    with fmt.open_envs(params.env, cfg.num_envs, env_seed, target) as envs:
        if role == "source":
            if model is None:
                raise ValueError("the source memory needs Q_S")
            net, meta = load_qnetwork(model, device)
            check_model_fits(str(model), net, meta, params.env)
            policy = epsilon_greedy(greedy_policy(net, device), cfg.source_epsilon, envs.n_actions, rng)
            epsilon, name = cfg.source_epsilon, "q_source_epsilon_greedy"
        else:
            policy, epsilon, name = random_policy(envs.n_actions, rng), 1.0, "uniform_random"
        progress = Progress(cfg.transitions, "transition", f"collect_{role}_memory")
        data, scores = collect(envs, policy, cfg.transitions, progress)
        progress.close()
        attrs = {"role": role, "env": asdict(params.env), "transform": transform, "policy": name,
                 "epsilon": epsilon, "seed": params.seed, "env_seed": env_seed, "n_actions": envs.n_actions,
                 **({"target_env": target.env} if target is not None and target.env else {}),
                 **fmt.memory_attrs(envs)}
    return data, attrs, scores
