"""ALE environments with the usual preprocessing, and the target transforms.

Preprocessing is ale_py's native vector environment, the same that gymnasium 1.x registers for
`ALE/*` ids: frame skip with a max over the last two frames, 84x84 grayscale, a stack of 4 frames,
up to `noop_max` no-op actions at the start of each game. Observations are (N,4,84,84) uint8.

Transform convention: a transform acts on the last two axes (height, width) of an array, alike on
every frame of a stack, and keeps the frame order. `rot90` is numpy's `np.rot90(x, 1, axes=(-2, -1))`,
a quarter turn counter-clockwise as the frame is displayed; `rot270` the clockwise quarter turn;
`hflip` mirrors left-right, `vflip` top-bottom.
"""

from __future__ import annotations

import difflib
import functools
import re

import numpy as np
from ale_py import roms
from ale_py.vector_env import AtariVectorEnv

from ktrl.config import EnvConfig
from ktrl.envs import Step
from ktrl.errors import KtError

TRANSFORMS = ("identity", "rot90", "rot180", "rot270", "hflip", "vflip")
_INVERSE = {"identity": "identity", "rot90": "rot270", "rot180": "rot180", "rot270": "rot90",
            "hflip": "hflip", "vflip": "vflip"}


def check_transform(name: str) -> str:
    """Return `name` if it is a known transform, else raise a one-line error."""
    if name not in TRANSFORMS:
        raise KtError(f"unknown target transform {name!r} (known: {', '.join(TRANSFORMS)})")
    return name


def apply_transform(frames: np.ndarray, name: str) -> np.ndarray:
    """(..., H, W) -> (..., H', W'), contiguous; rotations by 90 degrees swap H and W."""
    check_transform(name)
    if name == "identity":
        return frames
    if name in ("rot90", "rot180", "rot270"):
        k = {"rot90": 1, "rot180": 2, "rot270": 3}[name]
        out = np.rot90(frames, k, axes=(-2, -1))
    elif name == "hflip":
        out = frames[..., :, ::-1]
    else:
        out = frames[..., ::-1, :]
    return np.ascontiguousarray(out)


def inverse_transform(name: str) -> str:
    """The transform that undoes `name`."""
    return _INVERSE[check_transform(name)]


@functools.cache
def ale_games() -> frozenset[str]:
    """The ROM ids ale_py ships (read once)."""
    return frozenset(roms.get_all_rom_ids())


def ale_name(game: str) -> str:
    """The snake_case ROM id an ALE spelling names: pong, Pong, ALE/Pong-v5, PongNoFrameskip-v4
    and PongDeterministic-v4 all give 'pong'; SpaceInvaders gives 'space_invaders'. Pure string
    work: whether the ROM exists is `ale_games`'s question."""
    name = game.strip()
    name = name.removeprefix("ALE/")
    name = re.sub(r"-v\d+$", "", name)
    name = re.sub(r"(NoFrameskip|Deterministic)$", "", name)
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", name).lower()


def check_game(game: str) -> str:
    """Return `game` if ale_py ships its ROM, else raise a one-line error with close matches."""
    known = sorted(ale_games())
    if game not in known:
        close = difflib.get_close_matches(game.lower(), known, n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise KtError(f"env.game: unknown ALE game {game!r}{hint}")
    return game


class AtariEnvs:
    """N copies of one ALE game seen through a target transform, with same-step autoreset."""

    def __init__(self, cfg: EnvConfig, num_envs: int, seed: int, transform: str = "identity"):
        check_game(cfg.game)
        self.transform = check_transform(transform)
        if num_envs < 1:
            raise KtError(f"num_envs: must be >= 1, got {num_envs}")
        self.num_envs = num_envs
        self._seed = seed
        self._env = AtariVectorEnv(
            cfg.game, num_envs, num_threads=min(cfg.num_threads, num_envs),
            frameskip=cfg.frame_skip, noop_max=cfg.noop_max,
            repeat_action_probability=cfg.repeat_action_probability,
            reward_clipping=False, autoreset_mode="SameStep",
        )
        self.n_actions = int(self._env.single_action_space.n)
        self.obs_shape = (4, 84, 84)

    def reset(self) -> np.ndarray:
        obs, _ = self._env.reset(seed=self._seed)
        return apply_transform(obs, self.transform)

    def step(self, actions: np.ndarray) -> Step:
        obs, reward, term, trunc, info = self._env.step(np.asarray(actions, dtype=np.int64))
        done = term | trunc
        final = info["final_obs"] if done.any() else obs
        return Step(apply_transform(obs, self.transform), reward.astype(np.float32),
                    term.astype(bool), trunc.astype(bool), apply_transform(final, self.transform))

    def close(self) -> None:
        self._env.close()

    def __enter__(self) -> AtariEnvs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
