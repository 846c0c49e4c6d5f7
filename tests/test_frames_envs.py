import numpy as np

from ktrl.config import EnvConfig
from ktrl.formats.frames.envs import AtariEnvs
from ktrl.formats.frames.transforms import FrameTransform, apply_transform
from ktrl.play import collect, play_games, random_policy

PONG = EnvConfig("pong", 4, 30, 0.0, 2)


def test_real_pong_shapes_and_target_transform():
    turned = FrameTransform("rot90")
    with AtariEnvs(PONG, 2, seed=3) as src, AtariEnvs(PONG, 2, seed=3, transform=turned) as tgt:
        a, b = src.reset(), tgt.reset()
        assert a.shape == (2, 4, 84, 84) and a.dtype == np.uint8 and src.n_actions == 6
        np.testing.assert_array_equal(b, apply_transform(a, "rot90"))
        for _ in range(30):
            s, t = src.step(np.array([2, 3])), tgt.step(np.array([2, 3]))
        np.testing.assert_array_equal(t.obs, apply_transform(s.obs, "rot90"))
        assert not (s.obs[:, 0] == s.obs[:, 3]).all()  # a real stack of different frames


def test_play_games_plays_exactly_the_quota():
    with AtariEnvs(PONG, 3, seed=0) as envs:
        scores = play_games(envs, random_policy(envs.n_actions, np.random.default_rng(0)), 4)
    assert len(scores) == 4 and all(-21 <= s <= 21 for s in scores) and min(scores) < 0


def test_collect_records_true_next_states():
    with AtariEnvs(PONG, 2, seed=1) as envs:
        data, _ = collect(envs, random_policy(envs.n_actions, np.random.default_rng(1)), 50)
    assert data.obs.shape == (50, 4, 84, 84) and data.action.shape == (50,)
    # next_obs shares three frames with obs: the stack shifts by one frame
    np.testing.assert_array_equal(data.next_obs[:, :3], data.obs[:, 1:])
