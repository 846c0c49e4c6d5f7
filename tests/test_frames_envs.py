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


def test_start_seeds_find_one_game_per_no_op_start_and_a_start_decides_the_game():
    """ale_py starts a game after 1 .. noop_max - 1 no-op frames; with sticky actions off, two
    seeds with the same start play the same game under the same actions."""
    import dataclasses

    import pytest

    from ktrl.errors import KtError
    from ktrl.formats.frames.envs import start_seeds

    few = dataclasses.replace(PONG, noop_max=5)
    seeds = start_seeds(few, 1000)
    frames = []
    for s in seeds:
        with AtariEnvs(few, 1, s) as envs:
            frames += envs.reset_frames().tolist()
    assert frames == [1, 2, 3, 4] and seeds[0] >= 1000
    with AtariEnvs(few, 16, 2000) as envs:
        starts = envs.reset_frames()
        actions = np.random.default_rng(0).integers(0, 6, 120)
        for a in actions:
            obs = envs.step(np.full(16, a)).obs
    for start in set(starts.tolist()):
        same = np.flatnonzero(starts == start)
        assert all((obs[i] == obs[same[0]]).all() for i in same)
    assert len({obs[i].tobytes() for i in range(16)}) == len(set(starts.tolist())) > 1
    with pytest.raises(KtError, match="env.repeat_action_probability"):
        start_seeds(dataclasses.replace(few, repeat_action_probability=0.25), 0)
    assert start_seeds(dataclasses.replace(few, noop_max=0), 7) == [7]
