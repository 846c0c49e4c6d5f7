import copy

import pytest
import yaml
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from ktrl.config import ConfigError, Params, parse
from ktrl.params import load_params

DEFAULT = yaml.safe_load((ROOT / "params.yaml").read_text())


def _parse(data):
    return parse(Params, data, "params.yaml: ")


def _with(path: str, value):
    data = copy.deepcopy(DEFAULT)
    *parents, leaf = path.split(".")
    node = data
    for key in parents:
        node = node[key]
    if value is _DELETE:
        del node[leaf]
    else:
        node[leaf] = value
    return data


_DELETE = object()


def test_default_params_load_into_frozen_configs():
    params = load_params(ROOT / "params.yaml")
    assert params.source.pqn.num_envs == DEFAULT["source"]["pqn"]["num_envs"]
    with pytest.raises(AttributeError):
        params.source.total_steps = 1  # frozen


@pytest.mark.parametrize(("path", "value", "message"), [
    ("source.total_steps", 0, r"source\.total_steps: must be >= 1, got 0"),
    ("source.pqn.lr", -1.0, r"source\.pqn\.lr: must be > 0.0, got -1.0"),
    ("source.algo", "ppo", r"source\.algo: must be one of pqn, dqn, got 'ppo'"),
    ("source.eval_games", 5, r"source\.eval_games: must be >= 20"),
    ("source.eval_epsilon", 0.05, r"source\.eval_epsilon: must be <= 0.01"),
    ("source.layer_norm", "yes", r"source\.layer_norm: must be true or false"),
    ("memory.transitions", 1.5, r"memory\.transitions: must be an integer, got 1.5"),
    ("target.transform", "", r"target\.transform: must be a non-empty string"),
    ("target.shift", [1], r"target\.shift: must be a list of 2 values, got \[1\]"),
    ("target.shift", [1, 30], r"target\.shift: item 1: must be <= 20, got 30"),
    ("target.zoom", 2.0, r"target\.zoom: must be <= 1.5"),
    ("device", "tpu", r"device: must be one of auto, cpu, cuda"),
    ("lambda_q", -1, r"lambda_q: must be >= 0.0"),
    ("source.pqn.typo", 3, r"source\.pqn\.typo: unknown key"),
    ("lambda_qq", 1, r"params\.yaml: lambda_qq: unknown key"),
    ("source.pqn.gamma", _DELETE, r"source\.pqn\.gamma: missing key"),
    ("env", "pong", r"env: must be a mapping"),
])
def test_bad_values_are_refused_by_name(path, value, message):
    with pytest.raises(ConfigError, match=message):
        _parse(_with(path, value))


def test_int_accepted_for_float_but_bool_not_for_int():
    assert _parse(_with("source.pqn.lr", 1)).source.pqn.lr == 1.0
    with pytest.raises(ConfigError, match="must be an integer"):
        _parse(_with("seed", True))


def test_bad_files(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_params(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("seed: [1\nx: 2\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: not valid YAML at line 2: expected ',' or ']'"):
        load_params(bad)


@pytest.mark.parametrize("spelling, game", [
    ("pong", "pong"), ("Pong", "pong"), ("ALE/Pong-v5", "pong"), ("PongNoFrameskip-v4", "pong"),
    ("PongDeterministic-v4", "pong"), ("Pong-v5", "pong"), ("SpaceInvaders", "space_invaders"),
    ("CartPole-v1", "CartPole-v1"),
])
def test_game_spellings_name_one_game(tmp_path, spelling, game):
    data = _with("env.game", spelling)
    if game == "CartPole-v1":
        data = {**data, "target": {**data["target"], "transform": "orthogonal"},
                "correspondence": {**data["correspondence"], "generator": "linear"}}
    if game == "space_invaders":  # a game without scores of its own (ktrl.games) needs numbers
        data = {**data, "source": {**data["source"], "stop_score": 1000.0, "stop_gate": 800.0},
                "finetune": {**data["finetune"], "threshold": 500.0}}
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data))
    assert load_params(path).env.game == game


@pytest.mark.parametrize("spelling, message", [
    ("pongg", "params.yaml: env.game: unknown game 'pongg' (did you mean pong?)"),
    ("ALE/Pongg-v5", "params.yaml: env.game: unknown game 'ALE/Pongg-v5' (did you mean pong?)"),
    ("CartPol-v1", "params.yaml: env.game: unknown game 'CartPol-v1'"),
])
def test_unknown_game_refused_by_name(tmp_path, spelling, message):
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(_with("env.game", spelling)))
    with pytest.raises(ConfigError) as e:
        load_params(path)
    assert str(e.value).startswith(message)


@settings(max_examples=60, deadline=None)
@given(st.integers(min_value=-10**6, max_value=10**6))
def test_property_total_steps(value):
    data = _with("source.total_steps", value)
    if value >= 1:
        assert _parse(data).source.total_steps == value
    else:
        with pytest.raises(ConfigError, match="source.total_steps"):
            _parse(data)


@settings(max_examples=60, deadline=None)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=3), st.none()))
def test_property_epsilon(value):
    data = _with("memory.source_epsilon", value)
    ok = isinstance(value, float) and 0.0 <= value <= 1.0
    if ok:
        assert _parse(data).memory.source_epsilon == value
    else:
        with pytest.raises(ConfigError, match="memory.source_epsilon"):
            _parse(data)


def _leaves(cls=Params, prefix=""):
    """(dotted key, type, metadata) of every leaf field of the params configs."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            yield from _leaves(tp, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", tp, f.metadata


LEAVES = list(_leaves())


def _valid(tp, meta, value) -> bool:
    """The spec, independently of the parser: type, choices, finiteness and bounds."""
    import math
    import types
    import typing

    if typing.get_origin(tp) is types.UnionType:  # X | None
        inner = next(k for k in typing.get_args(tp) if k is not type(None))
        return value is None or _valid(inner, meta, value)
    if typing.get_origin(tp) is typing.Literal:
        return value in typing.get_args(tp) and type(value) is type(typing.get_args(tp)[0])
    if typing.get_origin(tp) is tuple:
        kinds = typing.get_args(tp)
        return (isinstance(value, list) and len(value) == len(kinds)
                and all(_valid(k, meta, v) for k, v in zip(kinds, value, strict=True)))
    if tp is bool:
        return isinstance(value, bool)
    if tp is str:
        return isinstance(value, str) and value != ""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    if tp is int and not isinstance(value, int):
        return False
    if not math.isfinite(value):
        return False
    checks = {"gt": value > (meta["gt"] if meta["gt"] is not None else -math.inf),
              "ge": value >= (meta["ge"] if meta["ge"] is not None else -math.inf),
              "lt": value < (meta["lt"] if meta["lt"] is not None else math.inf),
              "le": value <= (meta["le"] if meta["le"] is not None else math.inf)}
    return all(checks.values())


VALUES = st.one_of(st.integers(-10**7, 10**7), st.floats(allow_nan=True, allow_infinity=True),
                   st.booleans(), st.none(), st.text(max_size=6),
                   st.sampled_from(["pqn", "dqn", "rotation", "resnet", "lsgan", "rot90", "auto", "cpu"]),
                   st.lists(st.integers(), max_size=2))


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(LEAVES), VALUES)
def test_property_every_key_accepts_exactly_its_valid_values(leaf, value):
    key, tp, meta = leaf
    data = _with(key, value)
    if _valid(tp, meta, value):
        parsed = _parse(data)
        node = parsed
        for part in key.split("."):
            node = getattr(node, part)
        assert node == (tuple(value) if isinstance(value, list) else value)
    else:
        with pytest.raises(ConfigError, match=f"params.yaml: {key.replace('.', '[.]')}: "):
            _parse(data)
