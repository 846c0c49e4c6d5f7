"""The figures of vector states: the composite map of G_T and the target map."""

import numpy as np
import torch
from conftest import cartpole_memory

from ktrl.formats.registry import build_generator
from ktrl.formats.vectors.figures import composite_map


def test_composite_map_is_identity_for_the_true_inverse():
    data, tmap = cartpole_memory(500, 2, "orthogonal")
    g = build_generator("linear", dim=4, hidden=4)
    with torch.no_grad():
        g.core.weight.copy_(torch.from_numpy(np.linalg.inv(tmap.matrix)).float())
        g.core.bias.zero_()
    m, c, rms = composite_map(g, data.obs, tmap, torch.device("cpu"))
    np.testing.assert_allclose(m, np.eye(4), atol=1e-3)
    assert np.abs(c).max() < 1e-3 and rms < 1e-3
