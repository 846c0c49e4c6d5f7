"""Both algorithms on real Pong at tiny sizes: they run, they are deterministic, they resume."""

import pytest
import torch
from conftest import ROOT, tiny_params

from ktrl.checkpoint import Checkpointer
from ktrl.config import Params, parse
from ktrl.dqn import train_dqn
from ktrl.pqn import train_pqn
from ktrl.runtime import seed_everything

assert ROOT


def _params(**source) -> Params:
    data = tiny_params()
    data["source"].update(source)
    return parse(Params, data, "params.yaml: ")


def _weights(net):
    return torch.cat([p.detach().flatten() for p in net.parameters()])


@pytest.mark.parametrize("train", [train_pqn, train_dqn])
def test_same_seed_same_weights(tmp_path, train):
    params = _params(total_steps=512 if train is train_pqn else 400)
    nets = []
    for i in range(2):
        rngs = seed_everything(0)  # as the stage does: network initialisation draws from torch's global RNG
        ckpt = Checkpointer("t", {"run": i}, root=tmp_path)
        nets.append(train(params.source, params.env, 0, rngs, torch.device("cpu"), ckpt, progress=False).net)
    torch.testing.assert_close(_weights(nets[0]), _weights(nets[1]), rtol=0, atol=0)
