"""Vector-state tasks: gymnasium's classic-control environments, and the target maps of a state.

A vector task's observation is its state, a float32 vector of d numbers (CartPole-v1: cart
position, cart velocity, pole angle, pole angular velocity). The target task sees every state
through a fixed, seeded map o = A s + b:

    orthogonal          A a random orthogonal matrix (QR of a Gaussian, signs fixed), b = 0
    signed_permutation  A a permutation matrix with random signs, b = 0
    affine              A diagonal with scales log-uniform in [0.5, 2], b uniform in [-1, 1]

The map is drawn from `target.map_seed` alone and recorded in the target memory's attributes.
Actions keep their meaning, as for the frame transforms. A map defined outside the project is
named by import path (`package.module:function`, `FunctionMap`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import gymnasium as gym
import numpy as np

from ktrl.envs import Step
from ktrl.errors import KtError
from ktrl.imports import is_import_path, load_function, load_module

TRANSFORMS = ("identity", "orthogonal", "signed_permutation", "affine")


def check_classic_game(game: str, key: str = "env.game",
                       classic: bool = True) -> gym.envs.registration.EnvSpec:
    """The gymnasium spec of a task with a vector state and discrete actions: a classic-control
    one, or with `classic` False any registered id (`module:Name-v0` imports `module` first, from
    the working directory or the installed packages)."""
    if ":" in game:
        load_module(game.partition(":")[0], key)
        game = game.partition(":")[2]
    try:
        spec = gym.spec(game)
    except gym.error.Error:
        known = [k for k, s in gym.registry.items() if "classic_control" in str(s.entry_point)]
        raise KtError(f"{key}: unknown gymnasium task {game!r} (classic control: {', '.join(known)})") \
            from None
    if classic and "classic_control" not in str(spec.entry_point):
        raise KtError(f"{key}: {game!r} is not a classic-control task")
    probe = gym.make(spec.id)
    obs_space, act_space = probe.observation_space, probe.action_space
    probe.close()
    if not isinstance(act_space, gym.spaces.Discrete) or len(obs_space.shape) != 1:
        raise KtError(f"{key}: {game!r} needs discrete actions and a vector state, "
                      f"it has {act_space} and {obs_space}")
    return spec


def target_task(source: str, target_env: str) -> gym.envs.registration.EnvSpec:
    """The gymnasium spec of the target task: the source's where `target_env` is empty, else the
    task it names, which must have the source's actions and state size (a one-line error)."""
    spec = check_classic_game(source)
    if not target_env:
        return spec
    target = check_classic_game(target_env, "target.env", classic=False)
    s, t = gym.make(spec.id), gym.make(target.id)
    try:
        if s.action_space != t.action_space or s.observation_space.shape != t.observation_space.shape:
            raise KtError(f"target.env: {target_env!r} has {t.action_space} and states of shape "
                          f"{t.observation_space.shape}, the source {source!r} {s.action_space} and "
                          f"{s.observation_space.shape}: they must be the same")
    finally:
        s.close()
        t.close()
    return target


class VectorMap(NamedTuple):
    """o = matrix @ s + offset, and its inverse."""

    matrix: np.ndarray  # (d,d) float64
    offset: np.ndarray  # (d,) float64

    def apply(self, states: np.ndarray) -> np.ndarray:
        return (states @ self.matrix.T + self.offset).astype(np.float32)

    def invert(self, obs: np.ndarray) -> np.ndarray:
        return np.linalg.solve(self.matrix, (obs - self.offset).T).T.astype(np.float32)

    def attrs(self) -> dict[str, list]:
        return {"matrix": self.matrix.tolist(), "offset": self.offset.tolist()}

    @classmethod
    def from_attrs(cls, attrs: dict[str, list]) -> VectorMap:
        return cls(np.asarray(attrs["matrix"], np.float64), np.asarray(attrs["offset"], np.float64))


class FunctionMap(NamedTuple):
    """o = function(s) for a state map defined outside the project (`package.module:function`,
    a pure map of one (d,) float32 state to another); it has no inverse here."""

    path: str
    function: Callable[[np.ndarray], np.ndarray]

    def apply(self, states: np.ndarray) -> np.ndarray:
        out = np.empty(states.shape, np.float32)
        for i, s in enumerate(states.astype(np.float32)):
            o = np.asarray(self.function(s.copy()))
            if o.shape != s.shape:
                raise KtError(f"target.transform: {self.path} maps a state of shape {s.shape} to one of "
                              f"shape {o.shape}; it must keep the shape")
            out[i] = o
        return out

    def attrs(self) -> dict[str, str]:
        return {"function": self.path}


def vector_map(name: str, dim: int, seed: int) -> VectorMap | FunctionMap:
    """The target map `name` of a `dim`-dimensional state, drawn from `seed` alone, or the
    function an import path names."""
    if is_import_path(name):
        return FunctionMap(name, load_function(name, "target.transform"))
    if name not in TRANSFORMS:
        raise KtError(f"target.transform: {name!r} is not a vector-state transform "
                      f"(known: {', '.join(TRANSFORMS)})")
    rng = np.random.default_rng(seed)
    offset = np.zeros(dim)
    if name == "identity":
        matrix = np.eye(dim)
    elif name == "orthogonal":
        q, r = np.linalg.qr(rng.standard_normal((dim, dim)))
        matrix = q * np.sign(np.diag(r))  # uniform (Haar) over orthogonal matrices
    elif name == "signed_permutation":
        matrix = np.eye(dim)[rng.permutation(dim)] * rng.choice([-1.0, 1.0], dim)[:, None]
    else:
        matrix = np.diag(np.exp(rng.uniform(np.log(0.5), np.log(2.0), dim)))
        offset = rng.uniform(-1.0, 1.0, dim)
    return VectorMap(matrix, offset)


class ClassicEnvs:
    """N copies of one classic-control task seen through a target map, with same-step autoreset.

    Observations are (N,d) float32. Game i is seeded with `seed + i` at the first reset; later
    games of the same copy continue its random stream."""

    def __init__(self, game: str, num_envs: int, seed: int, transform: str = "identity",
                 map_seed: int = 0, target_env: str = ""):
        spec = target_task(game, target_env)
        if num_envs < 1:
            raise KtError(f"num_envs: must be >= 1, got {num_envs}")
        self.num_envs = num_envs
        self.transform = transform
        self._seed = seed
        self._envs = [gym.make(spec.id) for _ in range(num_envs)]
        self.dim = int(self._envs[0].observation_space.shape[0])
        self.n_actions = int(self._envs[0].action_space.n)
        self.obs_shape = (self.dim,)
        self.map_seed = map_seed
        self.map = vector_map(transform, self.dim, map_seed)
        self._actions = np.zeros(num_envs, np.int64)  # what `send` was given last

    def _see(self, states: np.ndarray) -> np.ndarray:
        return self.map.apply(states) if self.transform != "identity" else states.astype(np.float32)

    def reset(self) -> np.ndarray:
        return self._see(np.stack([e.reset(seed=self._seed + i)[0] for i, e in enumerate(self._envs)]))

    def send(self, actions: np.ndarray) -> None:
        """Keep the actions for `recv`, which steps the games (in this thread)."""
        self._actions = np.array(actions)

    def recv(self) -> Step:
        return self.step(self._actions)

    def step(self, actions: np.ndarray) -> Step:
        n = self.num_envs
        obs = np.empty((n, self.dim), np.float32)
        final = np.empty((n, self.dim), np.float32)
        reward = np.empty(n, np.float32)
        term, trunc = np.zeros(n, bool), np.zeros(n, bool)
        for i, (env, a) in enumerate(zip(self._envs, np.asarray(actions), strict=True)):
            o, reward[i], term[i], trunc[i], _ = env.step(int(a))
            final[i] = o
            obs[i] = env.reset()[0] if term[i] or trunc[i] else o
        return Step(self._see(obs), reward, term, trunc, self._see(final))

    def close(self) -> None:
        for env in self._envs:
            env.close()

    def __enter__(self) -> ClassicEnvs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
