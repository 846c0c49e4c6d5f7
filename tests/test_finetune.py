import dataclasses
import math

import numpy as np
import pytest
import torch
from conftest import tiny_params

from ktrl.checkpoint import Checkpointer
from ktrl.config import Params, parse
from ktrl.finetune import MappedEnvs, arm_settings, compare_arms, finetune, steps_to_threshold
from ktrl.formats.frames.envs import AtariEnvs
from ktrl.formats.frames.format import FRAMES
from ktrl.formats.frames.generators import RotationGenerator, build_generator
from ktrl.formats.frames.networks import QNetwork
from ktrl.formats.frames.transforms import FrameTransform
from ktrl.runtime import make_rngs


def _curve(rewards, games_per_point=10, every=100):
    return [{"step": every * (i + 1), "games": games_per_point * (i + 1), "reward": r}
            for i, r in enumerate(rewards)]


def test_steps_to_threshold_needs_a_full_window():
    curve = _curve([15.0, 12.0, 16.0, 20.0])  # 10, 20, 30, 40 games
    assert steps_to_threshold(curve, 15.0) == 300  # the first point (10 games) does not count
    assert steps_to_threshold(curve, 21.0) is None
    assert steps_to_threshold(_curve([float("nan"), 15.0]), 15.0) == 200


def test_compare_arms_by_hand():
    curves = {"transfer": _curve([18.0, 19.0, 20.0, 20.0]),
              "naive": _curve([-20.0, -19.0, -10.0, 5.0]),
              "scratch": _curve([-21.0, -15.0, 0.0, 12.0])}
    out = compare_arms(curves, threshold=10.0, budget=400)
    assert out["steps_to_threshold_transfer"] == 200
    assert out["steps_to_threshold_scratch"] == 400
    assert out["steps_to_threshold_naive"] is None
    assert out["training_time_reduction"] == 0.5
    assert out["scratch_censored"] is False
    assert out["first_window_reward_transfer"] == 19.0 and out["final_window_reward_scratch"] == 12.0
    assert out["transfer_ahead_of_scratch_at_every_point"] is True
    assert out["last_step_transfer"] == 400
    curves["transfer"] = curves["transfer"][:2]  # stopped early: compared where both were learning
    out = compare_arms(curves, threshold=10.0, budget=400)
    assert out["last_step_transfer"] == 200 and out["last_step_scratch"] == 400
    assert out["final_window_reward_transfer"] == 19.0 and out["training_time_reduction"] == 0.5
    assert out["transfer_ahead_of_scratch_at_every_point"] is True
    curves["scratch"] = _curve([-21.0, -15.0, 0.0, 5.0])  # scratch never gets there: a bound
    out = compare_arms(curves, threshold=10.0, budget=400)
    assert out["scratch_censored"] is True and out["training_time_reduction"] == 0.5


def test_mapped_envs_show_the_agent_g_of_the_target_frames():
    """Through G = the inverse turn, rotated Pong looks exactly like Pong to the agent."""
    params = parse(Params, tiny_params(), "params.yaml: ")
    g = RotationGenerator(-90.0)
    with AtariEnvs(params.env, 2, 3) as plain, AtariEnvs(params.env, 2, 3, FrameTransform("rot90")) as turned:
        mapped = MappedEnvs(turned, g, torch.device("cpu"), FRAMES)
        assert not g.training and not g.angle.requires_grad
        obs_plain, obs_mapped = plain.reset(), mapped.reset()
        assert obs_mapped.dtype == np.uint8
        inner = (slice(None), slice(None), slice(1, -1), slice(1, -1))
        np.testing.assert_array_equal(obs_mapped[inner], obs_plain[inner])
        for _ in range(5):
            a = np.array([2, 3])
            sp, sm = plain.step(a), mapped.step(a)
            np.testing.assert_array_equal(sm.obs[inner], sp.obs[inner])
            np.testing.assert_array_equal(sm.reward, sp.reward)
        assert mapped.stream.frames_mapped == 2 * 4 + 5 * 2  # each frame through G once


def test_pretrained_arms_explore_less_than_scratch():
    params = parse(Params, tiny_params(), "params.yaml: ")
    scratch, transfer = arm_settings(params, "scratch"), arm_settings(params, "transfer")
    assert scratch.pqn == params.source.pqn and scratch.total_steps == params.finetune.total_steps
    assert transfer.pqn == dataclasses.replace(params.source.pqn, eps_start=params.finetune.eps_start)
    slow = dataclasses.replace(params, finetune=dataclasses.replace(params.finetune, lr_scale=0.1))
    for arm in ("transfer", "naive"):
        cfg = arm_settings(slow, arm)
        assert cfg.pqn.lr == params.source.pqn.lr * 0.1 and cfg.dqn.lr == params.source.dqn.lr * 0.1
    assert arm_settings(slow, "scratch").pqn.lr == params.source.pqn.lr


@pytest.mark.parametrize("arm", ["transfer", "naive"])
def test_finetune_learns_q_and_leaves_g_alone(tmp_path, arm):
    params = parse(Params, tiny_params(), "params.yaml: ")
    q = QNetwork(6, params.source.width, params.source.layer_norm)
    g = build_generator("rotation", 4, 1)
    with torch.no_grad():
        g.angle.fill_(1.0)
    q0 = [w.detach().clone() for w in q.parameters()]
    result = finetune(params, arm, 1, make_rngs(1), torch.device("cpu"), Checkpointer("t", {}, root=tmp_path),
                      q, g if arm == "transfer" else None, progress=False)
    assert result.log.steps >= params.finetune.total_steps
    assert float(g.angle.detach()) == 1.0
    assert any(not torch.equal(a, b) for a, b in zip(q0, q.parameters(), strict=True))


def test_finetuning_through_g_with_overlap_is_the_same_run(tmp_path):
    """Each group of environments gets its own map (its own stream of frames through G)."""
    nets = []
    for overlap in (False, True):
        data = tiny_params()
        data["source"]["pqn"]["overlap"] = overlap
        params = parse(Params, data, "params.yaml: ")
        torch.manual_seed(0)
        q = QNetwork(6, params.source.width, params.source.layer_norm)
        g = build_generator("rotation", 4, 1)
        with torch.no_grad():
            g.angle.fill_(math.radians(-90.0))
        finetune(params, "transfer", 1, make_rngs(1), torch.device("cpu"),
                 Checkpointer("t", {"overlap": overlap}, root=tmp_path), q, g, progress=False)
        nets.append(torch.cat([w.detach().flatten() for w in q.parameters()]))
    torch.testing.assert_close(nets[0], nets[1], rtol=0, atol=0)
