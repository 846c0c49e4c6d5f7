"""The zero-shot command: Q_S on changed tasks with no correspondence, on the test games."""

import json

import pytest
import torch
import yaml
from conftest import tiny_params

from ktrl import zero_shot
from ktrl.errors import KtError
from ktrl.formats.frames.networks import QNetwork
from ktrl.formats.registry import save_qnetwork


def _setup(tmp_path):
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(tiny_params(), sort_keys=False))
    torch.manual_seed(0)
    q = tmp_path / "q.pt"
    save_qnetwork(q, QNetwork(6, 0.25, True), {"game": "pong"})
    return params, q


def test_the_identity_target_is_the_source_task_game_for_game(tmp_path, capsys):
    params, q = _setup(tmp_path)
    out = tmp_path / "zero_shot.json"
    zero_shot.main(["--params", str(params), "--q-source", str(q), "--transforms", "identity,rot90",
                    "--out", str(out)])
    scores = json.loads(out.read_text())["scores"]
    assert list(scores) == ["source", "random", "identity", "rot90"]
    assert all(len(v) == 2 and all(-21 <= s <= 21 for s in v) for v in scores.values())
    assert scores["identity"] == scores["source"]  # the same seeds and the same epsilon stream
    text = capsys.readouterr().out
    assert "| rot90 |" in text and "2 test games from seed 60000000" in text


def test_a_bad_transform_is_refused_before_any_game(tmp_path):
    params, q = _setup(tmp_path)
    out = tmp_path / "zero_shot.json"
    with pytest.raises(KtError, match="--transforms: .*rot45"):
        zero_shot.main(["--params", str(params), "--q-source", str(q), "--transforms", "rot90,rot45",
                        "--out", str(out)])
    assert not out.exists()
