"""Throughput benchmark: `python -m ktrl.benchmark [--params params.yaml] [--seconds 20]`.

Prints, for the params' environment and network, the environment-only ceiling (random actions,
no network) and the agent steps/s of each learning algorithm while it learns, in one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import tempfile
import time

import numpy as np
import torch

from ktrl.checkpoint import Checkpointer
from ktrl.config import Params, load_params
from ktrl.dqn import train_dqn
from ktrl.envs import AtariEnvs
from ktrl.pqn import train_pqn


def env_steps_per_second(params: Params, num_envs: int, seconds: float) -> float:
    rng = np.random.default_rng(0)
    with AtariEnvs(params.env, num_envs, seed=0) as envs:
        envs.reset()
        steps, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            envs.step(rng.integers(0, envs.n_actions, num_envs))
            steps += num_envs
        return steps / (time.perf_counter() - start)


def learning_steps_per_second(params: Params, algo: str, seconds: float) -> float:
    """Train for about `seconds` and return agent steps/s (DQN measured after learning starts)."""
    cfg = params.source
    if algo == "pqn":
        probe = cfg.pqn.num_envs * cfg.pqn.rollout_steps * 4
        run = dataclasses.replace(cfg, algo="pqn", total_steps=probe, checkpoint_seconds=1e9)
        train = train_pqn
    else:
        probe = 4000
        dqn = dataclasses.replace(cfg.dqn, learning_starts=1)
        run = dataclasses.replace(cfg, algo="dqn", total_steps=probe, checkpoint_seconds=1e9, dqn=dqn)
        train = train_dqn
    with tempfile.TemporaryDirectory() as tmp:
        def timed(steps: int) -> float:
            start = time.perf_counter()
            train(dataclasses.replace(run, total_steps=steps), params.env, 0, torch.device("cpu"),
                  Checkpointer("bench", {"s": steps, "t": time.time()}, root=tmp), progress=False)
            return time.perf_counter() - start

        t_probe = timed(probe)
        steps = max(probe, int(probe * seconds / t_probe))
        return steps / timed(steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds per measurement")
    args = parser.parse_args()
    params = load_params(args.params)
    torch.set_num_threads(os.cpu_count() or 1)
    cfg = params.source
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"game {params.env.game}, network width {cfg.width}, bf16 {cfg.bf16}")
    for n in sorted({1, cfg.pqn.num_envs}):
        rate = env_steps_per_second(params, n, args.seconds / 2)
        print(f"env only, {n:3d} envs, random actions : {rate:8.0f} agent steps/s")
    print(f"pqn learning ({cfg.pqn.num_envs} envs)          : "
          f"{learning_steps_per_second(params, 'pqn', args.seconds):8.0f} agent steps/s")
    print(f"dqn learning (1 env, update every {cfg.dqn.train_every})  : "
          f"{learning_steps_per_second(params, 'dqn', args.seconds):8.0f} agent steps/s")


if __name__ == "__main__":
    main()
