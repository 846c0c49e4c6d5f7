"""F_S of vector states: it beats copying, uses the action, and resumes."""

import dataclasses

import numpy as np
import torch
from conftest import cartpole_memory

from ktrl.config import EnvModelConfig
from ktrl.env_model_fit import split_indices
from ktrl.formats.registry import (
    load_env_model,
    save_env_model,
)
from ktrl.formats.vectors.env_model import train_vector_env_model
from ktrl.gan_losses import model_loss


def test_vector_env_model_beats_copying_and_uses_the_action(tmp_path):
    data, _ = cartpole_memory()
    cfg = EnvModelConfig(filters=8, blocks=3, epochs=5, batch_size=64, lr=0.003, val_fraction=0.1, hidden=64,
                         change_weight=5.0, dead_zone=0.05, bf16=False)
    rng = np.random.default_rng(0)
    split = split_indices(len(data.action), cfg.val_fraction, rng)
    model, m = train_vector_env_model(data, split, 2, cfg, torch.device("cpu"), rng)
    assert m["val_l1"] < 0.2 * m["copy_baseline_val_l1"]
    assert m["val_l1_other_action"] > 3 * m["val_l1"]
    save_env_model(tmp_path / "f.pt", model, {})
    loaded = load_env_model(tmp_path / "f.pt")
    x, a = torch.from_numpy(data.obs[:5]), torch.from_numpy(data.action[:5])
    torch.testing.assert_close(loaded(x, a), model(x, a))
    # L_M is small at the true inverse of a target map and large at a wrong map
    tdata, tmap = cartpole_memory(1000, 1, "signed_permutation")
    inv = torch.from_numpy(np.linalg.inv(tmap.matrix)).float()
    o, a, o2 = (torch.from_numpy(v) for v in (tdata.obs, tdata.action, tdata.next_obs))
    with torch.no_grad():
        right = float(model_loss(model, o @ inv.T, a, o2 @ inv.T))
        wrong = float(model_loss(model, o, a, o2))
    assert right < 0.3 * wrong


def test_vector_env_model_resumes_from_its_last_epoch(tmp_path, capsys):
    from ktrl.checkpoint import Checkpointer

    data, _ = cartpole_memory(600)
    one = EnvModelConfig(filters=8, blocks=3, epochs=1, batch_size=64, lr=0.003, val_fraction=0.1, hidden=16,
                         change_weight=5.0, dead_zone=0.05, bf16=False)
    ckpt = Checkpointer("vec", {"k": 1}, root=tmp_path)
    split = split_indices(len(data.action), one.val_fraction, np.random.default_rng(0))
    cpu = torch.device("cpu")
    _, first = train_vector_env_model(data, split, 2, one, cpu, np.random.default_rng(0), ckpt)
    two = dataclasses.replace(one, epochs=2)
    _, m = train_vector_env_model(data, split, 2, two, cpu, np.random.default_rng(0), ckpt)
    assert "resuming from checkpoint at epoch 1" in capsys.readouterr().err
    assert [h["epoch"] for h in m["history"]] == [1, 2] and m["history"][0] == first["history"][0]
