"""The vector-state format: chosen by env.game, its params refused for frames, its memories."""

import dataclasses

import numpy as np
import pytest
import yaml
from conftest import ROOT, cartpole_memory

from ktrl.config import ConfigError, EnvConfig, TargetConfig
from ktrl.errors import KtError
from ktrl.formats.frames.format import FRAMES
from ktrl.formats.registry import (
    check_params,
    state_format,
)
from ktrl.formats.vectors.envs import ClassicEnvs, VectorMap
from ktrl.formats.vectors.format import VECTORS
from ktrl.memory import read_memory, write_memory
from ktrl.params import load_params
from ktrl.presets import PRESETS, apply

CARTPOLE = EnvConfig("CartPole-v1", 4, 30, 0.0, 2)


def cartpole_params() -> dict:
    return apply(yaml.safe_load((ROOT / "params.yaml").read_text()), PRESETS["cartpole"])


def test_state_format_is_chosen_by_env_game():
    assert state_format(CARTPOLE) is VECTORS
    assert state_format(dataclasses.replace(CARTPOLE, game="pong")) is FRAMES


def test_params_refuse_a_transform_or_generator_of_the_other_format(tmp_path):
    p = load_params(ROOT / "params.yaml")
    vec = dataclasses.replace(p, env=CARTPOLE)
    with pytest.raises(ConfigError, match="target.transform: 'rot90' does not apply to vector states"):
        check_params(vec)
    ok = dataclasses.replace(vec, target=dataclasses.replace(p.target, transform="affine"))
    with pytest.raises(ConfigError, match="correspondence.generator: 'rotation' does not apply"):
        check_params(ok)
    with pytest.raises(ConfigError, match="target.transform: 'affine' does not apply to frames"):
        check_params(dataclasses.replace(p, target=dataclasses.replace(p.target, transform="affine")))
    with pytest.raises(ConfigError, match=r"target.transform: 'rot45' \(in 'rot90\+rot45'\) does not apply"):
        check_params(dataclasses.replace(p, target=dataclasses.replace(p.target, transform="rot90+rot45")))
    composed = dataclasses.replace(p.target, transform="rot90+invert")
    assert check_params(dataclasses.replace(p, target=composed)).target.transform == "rot90+invert"
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(cartpole_params()))
    assert load_params(path).correspondence.generator == "linear"
    weighted = cartpole_params()
    weighted["correspondence"]["cycle_change_weight"] = 5.0
    path.write_text(yaml.safe_dump(weighted))
    with pytest.raises(ConfigError, match="correspondence.cycle_change_weight: .*vector states"):
        load_params(path)
    for key, value in (("cycle_quantize", True), ("framewise", True)):
        frame_only = cartpole_params()
        frame_only["correspondence"][key] = value
        path.write_text(yaml.safe_dump(frame_only))
        with pytest.raises(ConfigError, match=f"correspondence.{key}: .*vector states"):
            load_params(path)


def test_vector_memory_round_trip_records_the_map(tmp_path):
    data, tmap = cartpole_memory(200, 0, "affine")
    with ClassicEnvs("CartPole-v1", 1, 0, "affine", 3) as envs:
        attrs = {"role": "target", "env": {"game": "CartPole-v1"}, "transform": "affine",
                 "policy": "uniform_random", "epsilon": 1.0, "seed": 0, "n_actions": 2,
                 **VECTORS.memory_attrs(envs)}
    write_memory(tmp_path / "t.zarr", data, attrs, 64)
    target = TargetConfig("affine", 3, 1.0, (0, 0), 1.0)
    back, got = read_memory(tmp_path / "t.zarr", expect=VECTORS.target_expect(target))
    np.testing.assert_array_equal(back.obs, data.obs)
    assert got["obs_dim"] == 4
    assert VectorMap.from_attrs(got["target_map"]).matrix.tolist() == tmap.matrix.tolist()
    with pytest.raises(KtError, match="attribute 'map_seed' is 3, expected 4"):
        other = dataclasses.replace(target, map_seed=4)
        read_memory(tmp_path / "t.zarr", expect=VECTORS.target_expect(other))
