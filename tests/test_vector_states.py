"""The vector-state plug-in: CartPole environments, target maps, networks, F_S and memories."""

import dataclasses

import numpy as np
import pytest
import torch
import yaml
from conftest import ROOT

from ktrl.config import ConfigError, EnvConfig, EnvModelConfig, TargetConfig
from ktrl.errors import KtError
from ktrl.formats.frames.format import FRAMES
from ktrl.formats.registry import (
    build_generator,
    check_params,
    load_env_model,
    load_generator,
    load_qnetwork,
    save_env_model,
    save_generator,
    save_qnetwork,
    state_format,
)
from ktrl.formats.vectors.env_model import train_vector_env_model
from ktrl.formats.vectors.envs import ClassicEnvs, VectorMap, vector_map
from ktrl.formats.vectors.figures import composite_map
from ktrl.formats.vectors.format import VECTORS
from ktrl.formats.vectors.networks import MLPDiscriminator, MLPQNetwork
from ktrl.gan_losses import model_loss
from ktrl.memory import read_memory, write_memory
from ktrl.params import load_params
from ktrl.play import collect, play_games, random_policy
from ktrl.presets import PRESETS, apply

CARTPOLE = EnvConfig("CartPole-v1", 4, 30, 0.0, 2)


def cartpole_params() -> dict:
    return apply(yaml.safe_load((ROOT / "params.yaml").read_text()), PRESETS["cartpole"])


@pytest.mark.parametrize("name", ["orthogonal", "signed_permutation", "affine"])
def test_target_maps_are_seeded_invertible_and_of_their_kind(name):
    a, b, other = vector_map(name, 4, 7), vector_map(name, 4, 7), vector_map(name, 4, 8)
    np.testing.assert_array_equal(a.matrix, b.matrix)
    assert not np.array_equal(a.matrix, other.matrix) or not np.array_equal(a.offset, other.offset)
    s = np.random.default_rng(0).standard_normal((10, 4)).astype(np.float32)
    np.testing.assert_allclose(a.invert(a.apply(s)), s, atol=1e-5)
    m = a.matrix
    if name == "orthogonal":
        np.testing.assert_allclose(m @ m.T, np.eye(4), atol=1e-12)
    elif name == "signed_permutation":
        assert set(np.abs(m).sum(0)) == {1.0} and set(np.unique(m)) <= {-1.0, 0.0, 1.0}
    else:
        scales = np.diag(m)
        assert np.count_nonzero(m - np.diag(scales)) == 0 and ((0.5 <= scales) & (scales <= 2)).all()
        assert np.abs(a.offset).max() <= 1.0 and np.abs(a.offset).max() > 0
    assert VectorMap.from_attrs(a.attrs()).matrix.tolist() == m.tolist()


def test_unknown_vector_transform_and_game_are_named():
    with pytest.raises(KtError, match="target.transform: 'rot90'"):
        vector_map("rot90", 4, 0)
    with pytest.raises(KtError, match="env.game: unknown gymnasium task 'CartPol-v1'"):
        ClassicEnvs("CartPol-v1", 1, 0)
    with pytest.raises(KtError, match="needs discrete actions"):
        ClassicEnvs("Pendulum-v1", 1, 0)


def test_real_cartpole_through_a_target_map_with_same_step_autoreset():
    with ClassicEnvs("CartPole-v1", 3, 5) as src, \
            ClassicEnvs("CartPole-v1", 3, 5, "signed_permutation", 2) as tgt:
        a, b = src.reset(), tgt.reset()
        assert a.shape == (3, 4) and a.dtype == np.float32 and src.n_actions == 2
        np.testing.assert_allclose(b, tgt.map.apply(a))
        ended = False
        for _ in range(60):  # always pushing right ends a game in about 10 steps
            s, t = src.step(np.ones(3, int)), tgt.step(np.ones(3, int))
            np.testing.assert_allclose(t.obs, tgt.map.apply(s.obs), atol=1e-6)
            done = s.terminated | s.truncated
            if done.any():
                ended = True
                # the final state is the end of the old game, obs already the start of a new one
                assert (np.abs(s.final_obs[done][:, 2]) > 0.2).all() and (np.abs(s.obs[done]) < 0.06).all()
        assert ended


def test_random_play_and_collection_on_cartpole():
    with ClassicEnvs("CartPole-v1", 4, 0) as envs:
        scores = play_games(envs, random_policy(2, np.random.default_rng(0)), 8)
        data, _ = collect(envs, random_policy(2, np.random.default_rng(1)), 100)
    assert len(scores) == 8 and 8 <= np.mean(scores) <= 60  # random CartPole lasts about 22 steps
    assert data.obs.shape == (100, 4) and data.obs.dtype == np.float32
    end = data.terminated
    assert end.any() and (np.abs(data.next_obs[end][:, 2]) > 0.2).all()  # true final states


def test_state_format_is_chosen_by_env_game():
    assert state_format(CARTPOLE) is VECTORS
    assert state_format(dataclasses.replace(CARTPOLE, game="pong")) is FRAMES


def test_params_refuse_a_transform_or_generator_of_the_other_format(tmp_path):
    p = load_params(ROOT / "params.yaml")
    vec = dataclasses.replace(p, env=CARTPOLE)
    with pytest.raises(ConfigError, match="target.transform: 'rot90' does not apply to vector states"):
        check_params(vec)
    ok = dataclasses.replace(vec, target=TargetConfig("affine", 0))
    with pytest.raises(ConfigError, match="correspondence.generator: 'rotation' does not apply"):
        check_params(ok)
    with pytest.raises(ConfigError, match="target.transform: 'affine' does not apply to frames"):
        check_params(dataclasses.replace(p, target=TargetConfig("affine", 0)))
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


def test_vector_networks_shapes_and_gradient_through_frozen_q():
    q = MLPQNetwork(2, 4, 16).requires_grad_(False)
    d = MLPDiscriminator(4, 8)
    g = build_generator("linear", dim=4, hidden=8)
    x = torch.randn(5, 4)
    assert q(x).shape == (5, 2) and d(x).shape == (5, 1) and g(x).shape == (5, 4)
    q(g(x)).sum().backward()
    assert g.core.weight.grad is not None and g.core.weight.grad.abs().sum() > 0
    assert all(w.grad is None for w in q.parameters())
    mlp = build_generator("mlp", dim=4, hidden=8)
    assert mlp(x).shape == (5, 4)


def test_generator_standardises_with_memory_statistics():
    g = build_generator("linear", dim=2, hidden=4)
    rng = np.random.default_rng(0)
    x_in = (rng.standard_normal((500, 2)) * [10.0, 0.1] + [5.0, -3.0]).astype(np.float32)
    x_out = (rng.standard_normal((500, 2)) * [2.0, 1.0] + [1.0, 1.0]).astype(np.float32)
    g.fit_scales(x_in, x_out)
    with torch.no_grad():
        g.core.weight.copy_(torch.eye(2))
        g.core.bias.zero_()
        y = g(torch.from_numpy(x_in)).numpy()
    np.testing.assert_allclose(y.mean(0), x_out.mean(0), atol=1e-3)
    np.testing.assert_allclose(y.std(0), x_out.std(0), rtol=1e-3)


def test_models_of_vector_states_round_trip_through_their_files(tmp_path):
    q = MLPQNetwork(2, 4, 8)
    save_qnetwork(tmp_path / "q.pt", q, {})
    q2, _ = load_qnetwork(tmp_path / "q.pt")
    assert isinstance(q2, MLPQNetwork)
    g = build_generator("mlp", dim=4, hidden=8)
    g.fit_scales(np.ones((3, 4), np.float32), np.zeros((3, 4), np.float32))
    save_generator(tmp_path / "g.pt", g, {})
    x = torch.randn(3, 4)
    torch.testing.assert_close(load_generator(tmp_path / "g.pt")(x), g.eval()(x))


def _cartpole_memory(n=3000, seed=0, transform="identity"):
    with ClassicEnvs("CartPole-v1", 8, seed, transform, 3) as envs:
        data, _ = collect(envs, random_policy(2, np.random.default_rng(seed)), n)
        return data, envs.map


def test_vector_env_model_beats_copying_and_uses_the_action(tmp_path):
    data, _ = _cartpole_memory()
    cfg = EnvModelConfig(filters=8, blocks=3, epochs=5, batch_size=64, lr=0.003, val_fraction=0.1, hidden=64,
                         change_weight=5.0, dead_zone=0.05, bf16=False)
    model, m = train_vector_env_model(data, 2, cfg, torch.device("cpu"), 0)
    assert m["val_l1"] < 0.2 * m["copy_baseline_val_l1"]
    assert m["val_l1_other_action"] > 3 * m["val_l1"]
    save_env_model(tmp_path / "f.pt", model, {})
    loaded = load_env_model(tmp_path / "f.pt")
    x, a = torch.from_numpy(data.obs[:5]), torch.from_numpy(data.action[:5])
    torch.testing.assert_close(loaded(x, a), model(x, a))
    # L_M is small at the true inverse of a target map and large at a wrong map
    tdata, tmap = _cartpole_memory(1000, 1, "signed_permutation")
    inv = torch.from_numpy(np.linalg.inv(tmap.matrix)).float()
    o, a, o2 = (torch.from_numpy(v) for v in (tdata.obs, tdata.action, tdata.next_obs))
    with torch.no_grad():
        right = float(model_loss(model, o @ inv.T, a, o2 @ inv.T))
        wrong = float(model_loss(model, o, a, o2))
    assert right < 0.3 * wrong


def test_composite_map_is_identity_for_the_true_inverse():
    data, tmap = _cartpole_memory(500, 2, "orthogonal")
    g = build_generator("linear", dim=4, hidden=4)
    with torch.no_grad():
        g.core.weight.copy_(torch.from_numpy(np.linalg.inv(tmap.matrix)).float())
        g.core.bias.zero_()
    m, c, rms = composite_map(g, data.obs, tmap, torch.device("cpu"))
    np.testing.assert_allclose(m, np.eye(4), atol=1e-3)
    assert np.abs(c).max() < 1e-3 and rms < 1e-3


def test_vector_memory_round_trip_records_the_map(tmp_path):
    data, tmap = _cartpole_memory(200, 0, "affine")
    with ClassicEnvs("CartPole-v1", 1, 0, "affine", 3) as envs:
        attrs = {"role": "target", "env": {"game": "CartPole-v1"}, "transform": "affine",
                 "policy": "uniform_random", "epsilon": 1.0, "seed": 0, "n_actions": 2,
                 **VECTORS.memory_attrs(envs)}
    write_memory(tmp_path / "t.zarr", data, attrs, 64)
    back, got = read_memory(tmp_path / "t.zarr", expect=VECTORS.target_expect(TargetConfig("affine", 3)))
    np.testing.assert_array_equal(back.obs, data.obs)
    assert got["obs_dim"] == 4
    assert VectorMap.from_attrs(got["target_map"]).matrix.tolist() == tmap.matrix.tolist()
    with pytest.raises(KtError, match="attribute 'map_seed' is 3, expected 4"):
        read_memory(tmp_path / "t.zarr", expect=VECTORS.target_expect(TargetConfig("affine", 4)))


def test_preset_flags_are_dvc_set_flags_of_real_keys():
    from ktrl.presets import flags, preset_params

    out = flags("cartpole")
    assert all(f.startswith("-S ") and "=" in f for f in out)
    assert "-S env.game=CartPole-v1" in out and "-S target.transform=signed_permutation" in out
    params = preset_params("cartpole", ROOT / "params.yaml")
    assert params.env.game == "CartPole-v1" and params.correspondence.generator == "linear"
    with pytest.raises(KeyError, match="source.nope: not a params key"):
        apply(yaml.safe_load((ROOT / "params.yaml").read_text()), {"source.nope": 1})


def test_vector_env_model_resumes_from_its_last_epoch(tmp_path, capsys):
    from ktrl.checkpoint import Checkpointer

    data, _ = _cartpole_memory(600)
    one = EnvModelConfig(filters=8, blocks=3, epochs=1, batch_size=64, lr=0.003, val_fraction=0.1, hidden=16,
                         change_weight=5.0, dead_zone=0.05, bf16=False)
    ckpt = Checkpointer("vec", {"k": 1}, root=tmp_path)
    _, first = train_vector_env_model(data, 2, one, torch.device("cpu"), 0, ckpt)
    two = dataclasses.replace(one, epochs=2)
    _, m = train_vector_env_model(data, 2, two, torch.device("cpu"), 0, ckpt)
    assert "resuming from checkpoint at epoch 1" in capsys.readouterr().err
    assert [h["epoch"] for h in m["history"]] == [1, 2] and m["history"][0] == first["history"][0]
