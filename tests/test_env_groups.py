"""Environments in groups that step in turn: the same games, the same run, in a different order."""

import numpy as np
import torch
from conftest import tiny_params

from ktrl.checkpoint import Checkpointer
from ktrl.config import EnvConfig, Params, parse
from ktrl.envs import EnvGroups
from ktrl.formats.frames.envs import AtariEnvs
from ktrl.pqn import acting_threads, train_pqn
from ktrl.presets import PRESETS, apply
from ktrl.runtime import seed_everything

PONG = EnvConfig("pong", 4, 30, 0.0, 2)


def _scripted(n_actions: int):
    """A policy of the step and the environment's index alone, and the calls it was given."""
    calls = []

    def act(t: int, part: slice, obs: np.ndarray) -> np.ndarray:
        calls.append((t, part.start, part.stop, len(obs)))
        return (t * 7 + np.arange(part.start, part.stop) * 3) % n_actions

    return act, calls


def test_groups_in_turn_play_the_games_of_one_set_of_environments():
    """Three Pong environments as groups of 2 and 1 against the three stepped together, through
    the end of a game (same-step autoreset, final observations and all)."""
    steps = 1100
    with AtariEnvs(PONG, 3, seed=5) as one, EnvGroups.open(
            lambda n, seed: AtariEnvs(PONG, n, seed), 3, 5, groups=2) as groups:
        assert [g.num_envs for g in groups.groups] == [2, 1] and groups.num_envs == 3
        obs_one, obs_groups = one.reset(), groups.reset()
        np.testing.assert_array_equal(obs_one, obs_groups)
        act, calls = _scripted(one.n_actions)
        played = list(groups.play(obs_groups, steps, act))
        assert len(played) == steps
        assert calls[:4] == [(0, 0, 2, 2), (0, 2, 3, 1), (1, 0, 2, 2), (1, 2, 3, 1)]
        ended = 0
        for t, got in enumerate(played):
            want = one.step((t * 7 + np.arange(3) * 3) % one.n_actions)
            for name, a, b in zip(want._fields, want, got, strict=True):
                np.testing.assert_array_equal(a, b, err_msg=f"step {t}: {name}")
            ended += int((want.terminated | want.truncated).sum())
        assert ended >= 1


def test_one_group_is_one_set_of_environments_stepped_in_order():
    with EnvGroups.open(lambda n, seed: AtariEnvs(PONG, n, seed), 2, 0, groups=1) as groups:
        act, calls = _scripted(groups.n_actions)
        assert len(list(groups.play(groups.reset(), 3, act))) == 3
    assert calls == [(0, 0, 2, 2), (1, 0, 2, 2), (2, 0, 2, 2)]


def _weights(net) -> torch.Tensor:
    return torch.cat([w.detach().flatten() for w in net.parameters()])


def _curve(run) -> list[str]:
    return [repr({k: v for k, v in point.items() if k != "seconds"}) for point in run.log.curve]


def _learn(tmp_path, data: dict, overlap: bool):
    data["source"]["pqn"]["overlap"] = overlap
    params = parse(Params, data, "params.yaml: ")
    ckpt = Checkpointer("t", {"overlap": overlap}, root=tmp_path)
    return train_pqn(params.source, params.env, 0, seed_everything(0), torch.device("cpu"), ckpt,
                     progress=False)


def test_overlap_is_the_same_pong_run(tmp_path):
    runs = [_learn(tmp_path, tiny_params(), overlap) for overlap in (False, True)]
    torch.testing.assert_close(_weights(runs[0].net), _weights(runs[1].net), rtol=0, atol=0)
    assert _curve(runs[0]) == _curve(runs[1])


def test_overlap_is_the_same_cartpole_run_through_game_ends(tmp_path):
    data = apply(tiny_params(), PRESETS["cartpole"])
    data["source"].update(algo="pqn", total_steps=4096, curve_every=256)
    data["source"]["pqn"].update(num_envs=8, rollout_steps=8)
    runs = [_learn(tmp_path, data, overlap) for overlap in (False, True)]
    assert runs[0].log.games >= 50
    torch.testing.assert_close(_weights(runs[0].net), _weights(runs[1].net), rtol=0, atol=0)
    assert _curve(runs[0]) == _curve(runs[1])


def test_acting_threads_leave_the_emulators_theirs():
    threads = torch.get_num_threads()
    assert acting_threads(False, 2) == threads
    assert acting_threads(True, 2) == max(1, threads - 2)
    assert acting_threads(True, threads + 5) == 1
