"""Scores that params.yaml leaves to the game."""

import pytest
import yaml
from conftest import ROOT

from ktrl.config import ConfigError
from ktrl.params import load_params


def _params(tmp_path, **changes):
    data = yaml.safe_load((ROOT / "params.yaml").read_text())
    for dotted, value in changes.items():
        section, key = dotted.split(".")
        data[section][key] = value
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_params(path)


def test_pong_keeps_the_scores_it_always_had(tmp_path):
    p = _params(tmp_path)
    assert (p.source.stop_score, p.source.stop_gate, p.finetune.threshold) == (18.0, 18.0, -5.0)


def test_breakout_learns_its_whole_budget_and_has_its_own_threshold(tmp_path):
    p = _params(tmp_path, **{"env.game": "breakout"})
    assert p.source.stop_score is None and p.source.stop_gate is None and p.finetune.threshold == 30.0


def test_a_number_given_is_kept_and_a_game_without_scores_needs_numbers(tmp_path):
    assert _params(tmp_path, **{"env.game": "breakout", "finetune.threshold": 50}).finetune.threshold == 50.0
    with pytest.raises(ConfigError, match="source.stop_score: null, and env.game 'space_invaders' has no "
                                          "score of its own"):
        _params(tmp_path, **{"env.game": "space_invaders"})
    given = {"env.game": "space_invaders", "source.stop_score": 1000, "source.stop_gate": 800,
             "finetune.threshold": 500}
    assert _params(tmp_path, **given).source.stop_score == 1000.0


def test_a_target_env_may_be_null_or_a_name_but_not_empty(tmp_path):
    assert _params(tmp_path).target.env is None
    assert _params(tmp_path, **{"target.env": "ALE/Pong-v5"}).target.env == "ALE/Pong-v5"
    with pytest.raises(ConfigError, match="target.env: must be a non-empty string"):
        _params(tmp_path, **{"target.env": ""})
