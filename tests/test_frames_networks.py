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
