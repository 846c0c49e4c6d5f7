"""Shared fixtures: tiny params for real Pong, and a temporary git+DVC copy of the repository."""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from ktrl.formats.vectors.envs import ClassicEnvs
from ktrl.play import collect, random_policy
from ktrl.runtime import native_bf16

ROOT = Path(__file__).resolve().parents[1]
SKIP = {".git", ".checkpoints", "models", "data", "metrics", ".pytest_cache", ".ruff_cache",
        "__pycache__", "dvc.lock", ".venv", "config.local", "dvc-remote"}


def tiny_params() -> dict:
    """The default params with sizes cut down so that a whole stage runs in seconds."""
    p = yaml.safe_load((ROOT / "params.yaml").read_text())
    p = copy.deepcopy(p)
    p["device"] = "cpu"
    # bf16 autocast where the CPU computes it natively; where torch emulates it, fp32 runs the tiny
    # pipelines 2-3x faster (the learner's bf16 path is covered by unit tests either way).
    if native_bf16() is None:
        for section in ("source", "env_model", "correspondence"):
            p[section]["bf16"] = False
    p["source"].update(total_steps=1024, eval_games=20, eval_envs=20, curve_every=256,
                       checkpoint_seconds=0.001)
    p["source"]["pqn"].update(num_envs=8, rollout_steps=16, minibatches=2)
    p["source"]["dqn"].update(replay_size=1000, learning_starts=200, eps_decay_steps=500)
    p["memory"].update(transitions=200, num_envs=4, chunk_transitions=100)
    p["env_model"].update(filters=4, blocks=2, epochs=1, batch_size=16)
    p["correspondence"].update(filters=4, blocks=1, disc_filters=4, disc_layers=2, steps=6, batch_size=4,
                               eval_every=3, eval_games=2, eval_envs=2, log_every=2, pool_size=4,
                               angle_candidates=4, search_batch=4,
                               checkpoint_seconds=0.001)
    p["evaluate"].update(games=2, num_envs=2)
    p["finetune"].update(total_steps=512, curve_every=128, checkpoint_seconds=0.001)
    p["report"].update(movie_steps=20)
    return p


def run(cmd: list[str], cwd: Path, check: bool = True, timeout: float = 600,
        env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "DVC_NO_ANALYTICS": "1", "PYTHONUNBUFFERED": "1", **(env or {})}
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def _ignore(directory: str, names: list[str]) -> set[str]:
    skip = set(SKIP) & set(names)
    if Path(directory).name == ".dvc":
        skip |= {"cache", "tmp"} & set(names)
    return skip | {n for n in names if ".tmp-" in n}


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    """A fresh copy of the project as its own git repo, on tiny params, committed."""
    dst = tmp_path / "repo"
    shutil.copytree(ROOT, dst, ignore=_ignore)
    (dst / "params.yaml").write_text(yaml.safe_dump(tiny_params(), sort_keys=False))
    run(["git", "init", "-q"], dst)
    run(["git", "config", "user.name", "test"], dst)
    run(["git", "config", "user.email", "test@example.com"], dst)
    run(["dvc", "config", "core.analytics", "false"], dst)
    run(["git", "add", "-A"], dst)
    run(["git", "commit", "-qm", "tiny"], dst)
    return dst


def cartpole_memory(n: int = 3000, seed: int = 0, transform: str = "identity"):
    """n transitions of random play on CartPole-v1 through `transform` (map seed 3), and the map."""
    with ClassicEnvs("CartPole-v1", 8, seed, transform, 3) as envs:
        data, _ = collect(envs, random_policy(2, np.random.default_rng(seed)), n)
        return data, envs.map


def read_json(path: Path) -> dict:
    return json.loads(path.read_text())


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test that runs DVC stages in a copy of the repository is slow: `make test-fast` skips it."""
    for item in items:
        if "repo" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)
