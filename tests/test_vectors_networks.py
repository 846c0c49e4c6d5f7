"""The networks of vector states: MLP Q-network, generators, discriminator and their files."""

import numpy as np
import torch

from ktrl.formats.registry import (
    build_generator,
    load_generator,
    load_qnetwork,
    save_generator,
    save_qnetwork,
)
from ktrl.formats.vectors.networks import MLPDiscriminator, MLPQNetwork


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
