"""params.yaml read and checked as a whole: its typed configs (`config`), env.game in its one
spelling, the scores it leaves to the game (`games`) and every key checked against that game's
state format (`formats.registry`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ktrl.config import ConfigError, Params, parse, read_yaml
from ktrl.formats.registry import canonical_game, check_params
from ktrl.games import with_game_scores


def load_params(path: str | Path = "params.yaml") -> Params:
    """Read and validate the whole params file."""
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must be a mapping of keys, got {type(data).__name__}")
    where = f"{Path(path).name}: "
    params = parse(Params, data, where)
    env = dataclasses.replace(params.env, game=canonical_game(params.env.game, where))
    return check_params(with_game_scores(dataclasses.replace(params, env=env), where), where)
