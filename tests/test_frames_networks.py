import torch

from ktrl.formats.frames.networks import QNetwork


def test_shapes_dtypes_and_value_range_convention():
    net = QNetwork(6, width=0.5, layer_norm=True).eval()
    obs = torch.randint(0, 256, (3, 4, 84, 84), dtype=torch.uint8)
    q_uint8 = net(obs)
    assert q_uint8.shape == (3, 6) and q_uint8.dtype == torch.float32
    torch.testing.assert_close(net(obs.float() / 255.0), q_uint8)


def test_differentiable_in_its_input():
    net = QNetwork(6).eval()
    x = torch.rand(2, 4, 84, 84, requires_grad=True)
    net(x)[:, 3].sum().backward()
    assert x.grad is not None and x.grad.shape == x.shape and x.grad.abs().sum() > 0


def test_width_scales_channels():
    assert sum(p.numel() for p in QNetwork(6, 0.5).parameters()) < sum(
        p.numel() for p in QNetwork(6, 1.0).parameters()) / 3


def test_channel_norm_normalises_the_channels_at_each_position_in_either_layout():
    net = QNetwork(6, width=0.5, layer_norm=True, norm="channels").eval()
    norm = net.features[1]
    x = torch.randn(2, 16, 20, 20)
    y = norm(x)
    torch.testing.assert_close(y.mean(1), torch.zeros(2, 20, 20), atol=1e-5, rtol=0)
    torch.testing.assert_close(y.var(1, unbiased=False), torch.ones(2, 20, 20), atol=1e-3, rtol=0)
    # The map norm would mix positions: its per-position means are not all 0.
    assert QNetwork(6, 0.5, True).features[1](x).mean(1).abs().max() > 0.1
    obs = torch.rand(3, 4, 84, 84)
    cl = QNetwork(6, 0.5, True, norm="channels").eval()
    cl.load_state_dict(net.state_dict())
    cl = cl.to(memory_format=torch.channels_last)
    torch.testing.assert_close(cl(obs.contiguous(memory_format=torch.channels_last)), net(obs),
                               rtol=1e-4, atol=1e-5)


def test_he_init_draws_fan_in_scaled_weights_and_zero_biases():
    torch.manual_seed(0)
    net = QNetwork(6, width=1.0, layer_norm=True, init="he")
    layers = [m for m in net.modules() if isinstance(m, (torch.nn.Conv2d, torch.nn.Linear))]
    for m, gain in zip(layers, [2.0] * 4 + [1.0], strict=True):
        fan_in = m.weight[0].numel()
        assert abs(m.weight.std().item() / (gain / fan_in) ** 0.5 - 1) < 0.1
        assert m.bias.abs().max() == 0
    # torch's default draws smaller weights (uniform, a third of the He variance) and biases.
    default = QNetwork(6, width=1.0, layer_norm=True).features[0]
    assert default.weight.std() < 0.7 * layers[0].weight.std() and default.bias.abs().max() > 0


def test_unknown_norm_or_init_is_named():
    import pytest
    with pytest.raises(ValueError, match="norm must be map or channels"):
        QNetwork(6, norm="batch")
