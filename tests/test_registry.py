"""The registry and the format interface, on both state formats alike: which game belongs to which
format, the params each refuses, and the model files of Q_S, F_S and G_T (each of the format's
generators) through save and load."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import yaml
from conftest import ROOT

from ktrl.config import ConfigError, Params, parse
from ktrl.formats.registry import (
    FORMATS,
    canonical_game,
    check_params,
    format_named,
    game_format,
    load_env_model,
    load_generator,
    load_qnetwork,
    save_env_model,
    save_generator,
    save_qnetwork,
)

GAMES = {"frames": "pong", "vectors": "CartPole-v1"}


def _params(fmt) -> Params:
    data = yaml.safe_load((ROOT / "params.yaml").read_text())
    data["env"]["game"] = GAMES[fmt.name]
    data["correspondence"]["generator"] = fmt.generators[0]
    data["target"]["transform"] = fmt.transforms[-1]
    return parse(Params, data, "params.yaml: ")


def _probe(fmt, params: Params):
    with fmt.open_envs(params.env, 1, 0) as envs:
        return envs.n_actions, tuple(envs.obs_shape), envs.reset()


@pytest.fixture(params=FORMATS, ids=[f.name for f in FORMATS])
def fmt(request):
    return request.param


def test_each_game_belongs_to_one_format_and_the_registry_finds_it(fmt):
    game = GAMES[fmt.name]
    assert canonical_game(game) == game and game_format(game) is fmt and format_named(fmt.name) is fmt
    assert [f for f in FORMATS if f.canonical(game) is not None] == [fmt]
    assert fmt.transforms[0] == "identity" and len(set(fmt.generators)) == len(fmt.generators)


def test_a_transform_or_generator_of_another_format_is_refused_by_name(fmt):
    params = _params(fmt)
    assert check_params(params) is params
    other = next(f for f in FORMATS if f is not fmt)
    foreign_t = next(t for t in other.transforms if t not in fmt.transforms)
    foreign_g = next(g for g in other.generators if g not in fmt.generators)
    target = dataclasses.replace(params.target, transform=foreign_t)
    refused = f"target.transform: '{foreign_t}' does not apply to {fmt.kind_words}"
    with pytest.raises(ConfigError, match=refused):
        check_params(dataclasses.replace(params, target=target))
    with pytest.raises(ConfigError, match=f"correspondence.generator: '{foreign_g}' does not apply"):
        check_params(dataclasses.replace(params, correspondence=dataclasses.replace(
            params.correspondence, generator=foreign_g)))


def test_memory_schema_fits_the_states_of_the_environments(fmt):
    params = _params(fmt)
    with fmt.open_envs(params.env, 2, 0) as envs:
        attrs = fmt.memory_attrs(envs)
        obs = envs.reset()
    dtype, shape = fmt.state_schema(attrs)
    assert obs.dtype == dtype and obs.shape[1:] == shape


def test_q_network_env_model_and_every_generator_come_back_from_their_files(fmt, tmp_path):
    params = _params(fmt)
    n_actions, shape, obs = _probe(fmt, params)
    torch.manual_seed(0)
    q = fmt.q_network(n_actions, shape, params.source).eval()
    save_qnetwork(tmp_path / "q.pt", q, {"game": params.env.game})
    q2, meta = load_qnetwork(tmp_path / "q.pt")
    x = torch.from_numpy(np.repeat(obs, 3, 0))
    torch.testing.assert_close(q2(x), q(x))
    assert meta == {"game": params.env.game}
    f = fmt.env_model(n_actions, shape, params.env_model).eval()
    save_env_model(tmp_path / "f.pt", f, {})
    a = torch.zeros(3, dtype=torch.int64)
    torch.testing.assert_close(load_env_model(tmp_path / "f.pt")(x, a), f(x, a))
    for kind in fmt.generators:
        cfg = dataclasses.replace(params.correspondence, generator=kind, filters=4, blocks=1)
        g = fmt.generator(cfg, shape).eval()
        save_generator(tmp_path / f"{kind}.pt", g, {})
        g2 = load_generator(tmp_path / f"{kind}.pt")
        xf = x.float() / 255.0 if x.dtype == torch.uint8 else x
        torch.testing.assert_close(g2(xf), g(xf), msg=kind)


def test_an_unknown_game_names_the_closest_ones_of_every_format():
    with pytest.raises(ConfigError, match=r"env.game: unknown game 'pongg' \(did you mean pong"):
        canonical_game("pongg")
    with pytest.raises(ConfigError, match="an ALE ROM id such as pong, or a gymnasium id such as CartPole"):
        canonical_game("zzzz")
    assert game_format(canonical_game("ALE/Pong-v5")).name == "frames"
