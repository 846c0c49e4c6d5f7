"""The identity-fit diagnostic trains a frame generator on G(s) = s and lets Q_S play through it."""

import numpy as np
import pytest
import torch
from conftest import tiny_params

from ktrl.config import Params, parse
from ktrl.errors import KtError
from ktrl.formats.frames.networks import QNetwork
from ktrl.identity_fit import identity_fit
from ktrl.play import Transitions
from ktrl.runtime import seed_everything


def _params(**target):
    p = tiny_params()
    p["target"].update(target)
    p["correspondence"].update(generator="resnet", downsampling=0, cycle_change_weight=5.0)
    return parse(Params, p, "params.yaml: ")


def test_identity_fit_learns_towards_the_copy_and_plays_the_target_task():
    rng = np.random.default_rng(0)
    n = 32
    obs = rng.integers(0, 256, (n, 4, 84, 84), dtype=np.uint8)
    mem = Transitions(obs, rng.integers(0, 6, n), np.zeros(n, np.float32), obs, np.zeros(n, bool),
                      np.zeros(n, bool))
    torch.manual_seed(0)
    q_net = QNetwork(6, 0.25, True).eval().requires_grad_(False)
    points = identity_fit(_params(transform="identity"), q_net, mem, seed_everything(0).numpy, updates=30,
                          evals=2, games=1)
    assert [p.update for p in points] == [15, 30]
    assert all(-21.0 <= p.mean_reward <= 21.0 for p in points)
    assert points[-1].l1 < points[0].l1  # it learns the copy


def test_identity_fit_refuses_a_target_that_is_not_the_identity():
    with pytest.raises(KtError, match="target.transform"):
        identity_fit(_params(transform="rot90"), None, None, None, updates=1, evals=1, games=1)
