"""ALE environments with the usual preprocessing, and the target transforms.

Preprocessing is ale_py's native vector environment, the same that gymnasium 1.x registers for
`ALE/*` ids: frame skip with a max over the last two frames, 84x84 grayscale, a stack of 4 frames,
up to `noop_max` no-op actions at the start of each game. Observations are (N,4,84,84) uint8.

The target transforms are in `transforms.py`.
"""

from __future__ import annotations

import difflib
import functools
import re

import numpy as np
from ale_py import ALEInterface, LoggerMode, roms
from ale_py.vector_env import AtariVectorEnv

from ktrl.config import EnvConfig
from ktrl.envs import Step
from ktrl.errors import KtError
from ktrl.formats.frames.transforms import FrameTransform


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


@functools.cache
def action_meanings(game: str) -> tuple[str, ...]:
    """The names of `game`'s minimal action set, in the order of the environments' actions."""
    ALEInterface.setLoggerMode(LoggerMode.Error)
    ale = ALEInterface()
    ale.loadROM(roms.get_rom_path(game))
    return tuple(a.name for a in ale.getMinimalActionSet())


def target_game(source: str, target_env: str) -> str:
    """The ROM id of the target task's game: the source's where `target_env` is empty, else the
    game it names, which must have the source's actions (a one-line error otherwise)."""
    if not target_env:
        return source
    game = ale_name(target_env)
    if game not in ale_games():
        raise KtError(f"target.env: {target_env!r} names no ALE game shipped with ale_py")
    if action_meanings(game) != action_meanings(source):
        raise KtError(f"target.env: {target_env!r} acts with {', '.join(action_meanings(game))}, the "
                      f"source {source!r} with {', '.join(action_meanings(source))}: they must be the same")
    return game


def start_seeds(cfg: EnvConfig, seed: int, limit: int = 4096, chunk: int = 32) -> list[int]:
    """One seed for each start a game of `cfg` can have, the first from `seed` on, by start.

    With repeat_action_probability 0 an ALE game is decided by its actions and by the no-op frames
    ale_py plays before it (1 .. noop_max - 1, read as the episode's frame number after reset), so
    greedy games from these seeds are every game a greedy policy can play (29 on the defaults)."""
    if cfg.repeat_action_probability > 0:
        raise KtError(f"env.repeat_action_probability: {cfg.repeat_action_probability} makes every game a "
                      "start of its own; a selection of one game per start needs 0")
    if cfg.noop_max <= 1:
        return [seed]  # every game starts alike
    wanted = set(range(1, cfg.noop_max))
    found: dict[int, int] = {}
    first = seed
    while first < seed + limit:
        with AtariEnvs(cfg, chunk, first) as envs:
            frames = envs.reset_frames()
        for i, frame in enumerate(frames.tolist()):
            found.setdefault(frame, first + i)
        if wanted <= found.keys():
            return [found[f] for f in sorted(found)]
        first += chunk
    missing = sorted(wanted - found.keys())
    raise KtError(f"env.noop_max: {cfg.noop_max}: no start with {missing} no-op frames in the {limit:,} "
                  f"seeds from {seed:,}")


class AtariEnvs:
    """N copies of one ALE game seen through a target transform, with same-step autoreset."""

    def __init__(self, cfg: EnvConfig, num_envs: int, seed: int,
                 transform: FrameTransform | None = None):
        check_game(cfg.game)
        self.transform = transform or FrameTransform()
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
        self.steps = 0  # agent steps since the first reset, which game ends do not reset

    def reset(self) -> np.ndarray:
        obs, _ = self._env.reset(seed=self._seed)
        self.steps = 0
        return self.transform(obs, self.steps)

    def reset_frames(self) -> np.ndarray:
        """Reset; the no-op frames each game began with, (N,) int: its start."""
        _, info = self._env.reset(seed=self._seed)
        self.steps = 0
        return np.asarray(info["episode_frame_number"], dtype=np.int64)

    def step(self, actions: np.ndarray) -> Step:
        self.send(actions)
        return self.recv()

    def send(self, actions: np.ndarray) -> None:
        """Start a step; the emulators run it in their own threads until `recv`."""
        self._env.send(np.asarray(actions, dtype=np.int64))

    def recv(self) -> Step:
        obs, reward, term, trunc, info = self._env.recv()
        self.steps += 1
        done = term | trunc
        final = info["final_obs"] if done.any() else obs
        return Step(self.transform(obs, self.steps), reward.astype(np.float32),
                    term.astype(bool), trunc.astype(bool), self.transform(final, self.steps))

    def close(self) -> None:
        self._env.close()

    def __enter__(self) -> AtariEnvs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
