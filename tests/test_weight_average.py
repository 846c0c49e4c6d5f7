import torch
from torch import nn

from ktrl.weight_average import average_start, average_step, with_weights


def test_the_average_moves_toward_the_weights_by_one_minus_the_decay_and_copies_counters():
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(3, 2), nn.BatchNorm1d(2))
    first = {k: v.clone() for k, v in net.state_dict().items()}
    average = average_start(net)
    with torch.no_grad():
        net[0].weight.add_(1.0)
        net[1].num_batches_tracked.fill_(7)
    average_step(average, net, 0.75)
    torch.testing.assert_close(average["0.weight"], first["0.weight"] + 0.25, rtol=0, atol=1e-6)
    torch.testing.assert_close(average["0.bias"], first["0.bias"], rtol=0, atol=0)
    assert average["1.num_batches_tracked"].item() == 7
    assert net[0].weight.data_ptr() != average["0.weight"].data_ptr()  # a copy, not the weights


def test_with_weights_is_a_copy_holding_them_in_the_same_mode():
    net = nn.Linear(2, 2).train()
    weights = {k: torch.zeros_like(v) for k, v in net.state_dict().items()}
    before = {k: v.clone() for k, v in net.state_dict().items()}
    out = with_weights(net, weights)
    assert out is not net and out.training
    assert all(torch.equal(v, torch.zeros_like(v)) for v in out.state_dict().values())
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items())
