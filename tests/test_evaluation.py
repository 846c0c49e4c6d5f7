import math

from ktrl.evaluation import mean_ci95, transfer_ratio


def test_mean_and_ci95_by_hand():
    mean, ci = mean_ci95([1.0, 3.0])
    # sample std of (1, 3) is sqrt(2); 1.96 * sqrt(2) / sqrt(2) = 1.96
    assert mean == 2.0 and math.isclose(ci, 1.96)
    assert mean_ci95([5.0, 5.0, 5.0]) == (5.0, 0.0)
    assert math.isnan(mean_ci95([4.0])[1])


def test_transfer_ratio_is_the_share_of_the_gap_closed():
    assert transfer_ratio(20.0, -20.0, 20.0) == 1.0
    assert transfer_ratio(0.0, -20.0, 20.0) == 0.5
    assert transfer_ratio(-20.0, -20.0, 20.0) == 0.0
    assert math.isnan(transfer_ratio(1.0, 5.0, 5.0))  # a source no better than random


def test_a_resumed_evaluation_keeps_the_finished_policies(tmp_path):
    import torch
    from conftest import tiny_params

    from ktrl.checkpoint import Checkpointer
    from ktrl.config import Params, parse
    from ktrl.evaluation import POLICIES, evaluate_policies
    from ktrl.formats.frames.generators import RotationGenerator
    from ktrl.formats.frames.networks import QNetwork

    params = parse(Params, tiny_params(), "params.yaml: ")
    ckpt = Checkpointer("evaluate", {}, root=tmp_path)
    ckpt.save({"transfer": [7.0, 8.0]})  # as left by a run killed after its first policy
    scores = evaluate_policies(params, QNetwork(6, 0.25, True), RotationGenerator(), torch.device("cpu"),
                               5, ckpt)
    assert list(scores) == list(POLICIES) and scores["transfer"] == [7.0, 8.0]
    assert all(len(scores[p]) == params.evaluate.games for p in POLICIES)
    assert all(-21 <= s <= 21 for p in POLICIES[1:] for s in scores[p])
    assert ckpt.load() == scores
