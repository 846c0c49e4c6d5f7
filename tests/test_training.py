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
    results = []
    for i in range(2):
        rngs = seed_everything(0)  # as the stage does: network initialisation draws from torch's global RNG
        ckpt = Checkpointer("t", {"run": i}, root=tmp_path)
        results.append(train(params.source, params.env, 0, rngs, torch.device("cpu"), ckpt, progress=False))
    torch.testing.assert_close(_weights(results[0].net), _weights(results[1].net), rtol=0, atol=0)
    # Where the time went: each phase took some, and together no more than the run.
    phases = results[0].phase_metrics()
    assert set(phases) == {"env_seconds", "act_seconds", "learn_seconds"}
    assert all(s > 0 for s in phases.values())
    assert sum(phases.values()) <= results[0].log.seconds + 0.15  # each phase is rounded to 0.1 s


def test_a_run_stops_once_its_window_has_held_the_threshold(tmp_path):
    """CartPole games end within steps: with a threshold every game meets, a run stops 5 games
    after its first full window of 20, long before its budget, at the same step for the same seed
    (PQN; DQN checks the same rule between its chunks, on frames only)."""
    train = train_pqn
    from ktrl.presets import PRESETS, apply
    from ktrl.training import EarlyStop

    data = apply(tiny_params(), PRESETS["cartpole"])
    data["source"].update(algo="pqn", total_steps=20_000)
    data["source"]["pqn"].update(num_envs=4, rollout_steps=8)
    params = parse(Params, data, "params.yaml: ")
    steps = []
    for i in range(2):
        rngs = seed_everything(0)
        ckpt = Checkpointer("t", {"run": i}, root=tmp_path)
        log = train(params.source, params.env, 0, rngs, torch.device("cpu"), ckpt, progress=False,
                    stop=EarlyStop(threshold=1.0, games=5)).log
        assert log.held >= 5 and 25 <= log.games < 60 and log.steps < 20_000
        steps.append(log.steps)
    assert steps[0] == steps[1]
