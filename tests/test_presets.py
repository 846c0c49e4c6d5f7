"""Presets: named many-key experiments as dvc -S flags of real keys."""

import dataclasses

import pytest
import yaml
from conftest import ROOT

from ktrl.presets import PRESETS, apply, flags, preset_params


def test_preset_flags_are_dvc_set_flags_of_real_keys():
    out = flags("cartpole")
    assert all(f.startswith("-S ") and "=" in f for f in out)
    assert "-S env.game=CartPole-v1" in out and "-S target.transform=signed_permutation" in out
    params = preset_params("cartpole", ROOT / "params.yaml")
    assert params.env.game == "CartPole-v1" and params.correspondence.generator == "linear"
    with pytest.raises(KeyError, match="source.nope: not a params key"):
        apply(yaml.safe_load((ROOT / "params.yaml").read_text()), {"source.nope": 1})


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_is_a_valid_run_of_the_params(name):
    params = preset_params(name, ROOT / "params.yaml")
    assert flags(name) and all(f.startswith("-S ") for f in flags(name))
    if name.startswith("exp") and "-no-" not in name:
        assert params.correspondence.framewise
        own_play = name.endswith(("-simple", "-long", "-starts", "-eps"))
        assert params.memory.source_epsilon == (0.05 if own_play else 1.0)


def test_the_simpler_recipe_is_the_recipe_with_m_s_from_q_s_play():
    for name in ("exp1-fw", "exp2-rr-fw"):
        assert PRESETS[f"{name}-simple"] == {k: v for k, v in PRESETS[name].items()
                                             if k != "memory.source_epsilon"}
    assert PRESETS["exp1-fw-simple"] == PRESETS["exp1-fw-no-random-ms"]
    long = preset_params("exp1-fw-long", ROOT / "params.yaml").correspondence
    assert (long.steps, long.eval_games, long.stop_fraction) == (1200, 10, 0.9)
    assert {k: v for k, v in PRESETS["exp1-fw-long"].items() if k != "correspondence.eval_games"} \
        == {k: v for k, v in PRESETS["exp1-fw-simple"].items() if k != "correspondence.steps"}
    starts = preset_params("exp1-fw-starts", ROOT / "params.yaml").correspondence
    assert starts.eval_starts and dataclasses.replace(starts, eval_starts=False, eval_games=10) == long
    eps = preset_params("exp1-fw-starts-eps", ROOT / "params.yaml")
    assert dataclasses.replace(eps.correspondence, eval_epsilon=0.0) == starts
    assert eps.correspondence.eval_epsilon == eps.evaluate.epsilon


def test_each_ablation_row_undoes_exactly_its_part_of_the_recipe():
    from ktrl.presets import ABLATED

    defaults = yaml.safe_load((ROOT / "params.yaml").read_text())
    full = preset_params("exp1-fw", ROOT / "params.yaml")
    for part, keys in ABLATED.items():
        row = PRESETS[f"exp1-fw-no-{part}"]
        assert set(PRESETS["exp1-fw"]) - set(row) == set(keys)
        params = preset_params(f"exp1-fw-no-{part}", ROOT / "params.yaml")
        for key in keys:
            section, name = key.split(".")
            assert getattr(getattr(params, section), name) == defaults[section][name]
            assert getattr(getattr(params, section), name) != getattr(getattr(full, section), name)


def test_the_headline_recipes_print_as_they_ran():
    from ktrl.presets import PRESETS

    assert PRESETS["exp1-fw-800"]["correspondence.steps"] == 800
    assert PRESETS["exp2-rr-fw"]["correspondence.generator"] == "resnet_rotation"
    assert "-S correspondence.cycle_noise=0.02" in flags("exp2-rr-fw")
