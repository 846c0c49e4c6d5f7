"""Presets: named many-key experiments as dvc -S flags of real keys."""

import pytest
import yaml
from conftest import ROOT

from ktrl.presets import apply, flags, preset_params


def test_preset_flags_are_dvc_set_flags_of_real_keys():
    out = flags("cartpole")
    assert all(f.startswith("-S ") and "=" in f for f in out)
    assert "-S env.game=CartPole-v1" in out and "-S target.transform=signed_permutation" in out
    params = preset_params("cartpole", ROOT / "params.yaml")
    assert params.env.game == "CartPole-v1" and params.correspondence.generator == "linear"
    with pytest.raises(KeyError, match="source.nope: not a params key"):
        apply(yaml.safe_load((ROOT / "params.yaml").read_text()), {"source.nope": 1})
