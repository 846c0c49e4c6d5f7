"""The registry: the one module that names the state formats. It finds the format of a game, checks
the params against it, and saves and loads the model files of Q_S, F_S and G_T, whichever format
they belong to. A new format is a folder beside `frames/` and `vectors/` and one entry in FORMATS."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

from ktrl.config import ConfigError, EnvConfig, Params
from ktrl.errors import KtError
from ktrl.formats.base import StateFormat
from ktrl.formats.frames.format import FRAMES
from ktrl.formats.vectors.format import VECTORS
from ktrl.modelio import load_module, save_module

FORMATS: tuple[StateFormat, ...] = (FRAMES, VECTORS)
G_FORMAT = "ktrl.generator/1"


def format_named(name: str) -> StateFormat:
    """The format a memory's attributes name (state_format)."""
    for fmt in FORMATS:
        if fmt.name == name:
            return fmt
    raise ValueError(f"unknown state_format {name!r} (known: {', '.join(f.name for f in FORMATS)})")


def canonical_game(game: str, where: str = "params.yaml: ") -> str:
    """env.game in the one spelling the stages use (an ALE game: its snake_case ROM id; a
    gymnasium task: its id as written). Anything else is refused with the closest names."""
    for fmt in FORMATS:
        name = fmt.canonical(game)
        if name is not None:
            return name
    close = [s for fmt in FORMATS for s in fmt.suggestions(game)][:3]
    hint = (f" (did you mean {', '.join(close)}?)" if close
            else f" ({', or '.join(fmt.game_example for fmt in FORMATS)})")
    raise ConfigError(f"{where}env.game: unknown game {game!r}{hint}")


def game_format(game: str) -> StateFormat:
    """The format of a game in its canonical spelling."""
    for fmt in FORMATS:
        if fmt.canonical(game) == game:
            return fmt
    raise KtError(f"env.game: {game!r} is no game of any state format ({', '.join(f.name for f in FORMATS)})")


def state_format(env_cfg: EnvConfig) -> StateFormat:
    """The format of `env.game`'s states."""
    return game_format(env_cfg.game)


def check_params(params: Params, where: str = "params.yaml: ") -> Params:
    """Refuse a transform, generator or key that does not fit env.game's state format."""
    fmt = state_format(params.env)
    game = params.env.game
    spec = params.target.transform
    bad = fmt.unknown_transform(spec)
    if bad is not None:
        part = f" (in {spec!r})" if bad != spec else ""
        raise ConfigError(f"{where}target.transform: {bad!r}{part} does not apply to {fmt.kind_words} of "
                          f"env.game {game!r} (use {', '.join(fmt.transforms)})")
    if params.correspondence.generator not in fmt.generators:
        raise ConfigError(f"{where}correspondence.generator: {params.correspondence.generator!r} does "
                          f"not apply to {fmt.kind_words} of env.game {game!r} "
                          f"(use {', '.join(fmt.generators)})")
    fmt.check_params(params, where)
    c = params.correspondence
    if c.cycle_noise > 0.0 and not c.cycle_quantize:
        raise ConfigError(f"{where}correspondence.cycle_noise: is added before the cycle's rounding; "
                          "set correspondence.cycle_quantize: true, or use 0")
    return params


# --- model files ---

def _file_format(net: nn.Module, which: str) -> str:
    for fmt in FORMATS:
        name, cls = getattr(fmt.files, which)
        if isinstance(net, cls):
            return name
    raise TypeError(f"{type(net).__name__} belongs to no state format")


def save_qnetwork(path: str | Path, net: nn.Module, meta: dict[str, Any]) -> None:
    save_module(path, _file_format(net, "q"), net, meta)


def load_qnetwork(path: str | Path, device: torch.device | str = "cpu") -> tuple[nn.Module, dict]:
    """The Q-network a file holds, of whichever format."""
    return load_module(path, dict(f.files.q for f in FORMATS), None, "train_source", device)


def save_env_model(path: str | Path, model: nn.Module, meta: dict[str, Any]) -> None:
    save_module(path, _file_format(model, "env_model"), model, meta)


def load_env_model(path: str | Path, device: torch.device | str = "cpu") -> nn.Module:
    """F_S of whichever format the file holds."""
    return load_module(path, dict(f.files.env_model for f in FORMATS), None, "train_env_model", device)[0]


def build_generator(kind: str, **arch: Any) -> nn.Module:
    """The generator of a G_T file's `arch`; a kind of no format is a KeyError (a bad file)."""
    for fmt in FORMATS:
        if kind in fmt.generators:
            return fmt.build_generator(kind, **arch)
    raise KeyError(f"unknown generator {kind!r}")


def save_generator(path: str | Path, g_t: nn.Module, meta: dict[str, Any]) -> None:
    save_module(path, G_FORMAT, g_t, meta)


def load_generator(path: str | Path, device: torch.device | str = "cpu") -> nn.Module:
    return load_module(path, G_FORMAT, build_generator, "learn_correspondence", device)[0]


def check_model_fits(path: str, model: nn.Module, meta: dict[str, Any], env_cfg: EnvConfig) -> nn.Module:
    """Refuse a Q_S or F_S file made for another game, action count or state shape than env.game's,
    with one line naming the file, what it holds and what the params ask for."""
    trained = meta.get("game")
    if trained is not None:
        try:
            trained = canonical_game(str(trained))
        except KtError:
            pass
        if trained != env_cfg.game:
            raise KtError(f"{path}: made for env.game {meta['game']!r}, the params have {env_cfg.game!r}")
    with state_format(env_cfg).open_envs(env_cfg, 1, 0) as envs:
        n_actions, obs_shape = envs.n_actions, tuple(envs.obs_shape)
    arch = getattr(model, "arch", {})
    if arch.get("n_actions") is not None and arch["n_actions"] != n_actions:
        raise KtError(f"{path}: has {arch['n_actions']} actions, env.game {env_cfg.game!r} has {n_actions}")
    size = arch.get("in_channels", arch.get("dim"))
    if size is not None and size != obs_shape[0]:
        raise KtError(f"{path}: takes states of size {size} in their first axis, env.game "
                      f"{env_cfg.game!r} gives states of shape {obs_shape}")
    return model
