"""Vector-state environments: gymnasium's classic control seen through seeded target maps."""

import numpy as np
import pytest

from ktrl.errors import KtError
from ktrl.formats.vectors.envs import ClassicEnvs, VectorMap, vector_map
from ktrl.play import collect, play_games, random_policy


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
