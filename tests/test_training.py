"""Both algorithms on real Pong at tiny sizes: they run, they are deterministic, they resume."""

import pytest
import torch
from conftest import ROOT, tiny_params

from ktrl.checkpoint import Checkpointer
from ktrl.config import Params, parse
from ktrl.dqn import train_dqn
from ktrl.formats.frames.networks import ChannelLayerNorm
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


def _cartpole(total_steps: int = 20_000) -> Params:
    from ktrl.presets import PRESETS, apply

    data = apply(tiny_params(), PRESETS["cartpole"])
    data["source"].update(algo="pqn", total_steps=total_steps, curve_every=256)
    data["source"]["pqn"].update(num_envs=4, rollout_steps=8)
    return parse(Params, data, "params.yaml: ")


def test_an_eval_stop_evaluates_only_on_a_full_window_at_the_score_and_at_most_every_n_steps():
    from ktrl.progress import LearningLog
    from ktrl.training import EvalStop

    answers = iter([[0.0, 2.0], [9.0, 11.0]])
    calls = []

    def evaluate(net):
        calls.append(net.training)
        return next(answers)

    stop, net = EvalStop(every=100, score=5.0, evaluate=evaluate), torch.nn.Linear(1, 1)
    log = stop.log(1000, 10)
    log.add_games([9.0] * 19)
    assert not stop.reached(log, net) and not calls  # 19 games: no full window yet
    log.add_games([9.0])
    log.steps = 40
    assert not stop.reached(log, net)  # evaluated: a mean of 1 does not stop it
    log.steps = 120
    assert not stop.reached(log, net) and len(calls) == 1  # 80 steps since: not yet
    log.steps = 140
    assert stop.reached(log, net)  # 100 steps since: evaluated again, a mean of 10
    assert calls == [False, False] and net.training  # evaluated in eval mode, given back as it was
    assert log.evals == [{"step": 40, "score": 1.0, "games": 2}, {"step": 140, "score": 10.0, "games": 2}]
    back = LearningLog(1000, 10)
    back.restore(log.state())
    assert back.evals == log.evals and back.phase_seconds["eval"] >= 0.0


def test_a_gate_below_the_score_evaluates_from_a_lower_learning_mean():
    from ktrl.training import EvalStop

    calls = []
    stop = EvalStop(every=100, score=5.0, evaluate=lambda net: calls.append(1) or [6.0, 6.0], gate=3.0)
    net = torch.nn.Linear(1, 1)
    log = stop.log(1000, 10)
    log.add_games([2.0] * 20)
    assert not stop.reached(log, net) and not calls  # a learning mean of 2: below the gate
    log.add_games([4.0] * 20)
    assert stop.reached(log, net) and calls == [1]  # 4: under the score, over the gate


def test_a_source_run_stops_at_the_first_evaluation_that_scores_and_is_the_run_without_the_stop_until_then(
        tmp_path):
    """CartPole: every game scores 8 or more, so with stop_score 5 the first evaluation after a
    full window stops learning. Until then the curve is that of the run without the rule."""
    import dataclasses

    from ktrl.source import train_source

    base = _cartpole()
    params = dataclasses.replace(base, source=dataclasses.replace(
        base.source, stop_every=2048, stop_score=5.0, stop_games=3))
    outcome = train_source(params, seed_everything(0), torch.device("cpu"),
                           Checkpointer("stop", {}, root=tmp_path), progress=False)
    m = outcome.metrics
    assert m["stopped_early"] and m["env_steps"] < 20_000
    assert len(m["stop_evaluations"]) == 1 and m["stop_evaluations"][0]["games"] == 3
    assert m["stop_evaluations"][0]["score"] >= 5.0 and m["eval_seconds"] >= 0.0
    full = train_source(base, seed_everything(0), torch.device("cpu"),
                        Checkpointer("full", {}, root=tmp_path), progress=False)
    assert not full.metrics["stopped_early"] and full.metrics["stop_evaluations"] == []
    assert "eval_seconds" not in full.metrics
    drop = ("seconds",)
    assert [{k: v for k, v in p.items() if k not in drop} for p in outcome.curve] == \
        [{k: v for k, v in p.items() if k not in drop} for p in full.curve[:len(outcome.curve)]]
    assert len(full.curve) > len(outcome.curve)


def test_channels_last_is_the_same_learning_up_to_float_rounding(tmp_path):
    nets = {}
    for layout in (False, True):
        data = tiny_params()
        data["source"].update(total_steps=512)
        data["source"]["pqn"]["channels_last"] = layout
        params = parse(Params, data, "params.yaml: ")
        ckpt = Checkpointer("t", {"layout": layout}, root=tmp_path)
        nets[layout] = train_pqn(params.source, params.env, 0, seed_everything(0), torch.device("cpu"), ckpt,
                                 progress=False).net
    conv = nets[True].features[0].weight
    assert conv.is_contiguous(memory_format=torch.channels_last) and not conv.is_contiguous()
    torch.testing.assert_close(_weights(nets[True]), _weights(nets[False]), rtol=1e-4, atol=1e-5)


def test_the_reference_network_and_optimizer_are_deterministic_and_each_option_is_live(tmp_path):
    def run(name, optimizer="radam"):
        data = tiny_params()
        data["source"].update(total_steps=512, conv_norm="channels", init="he")
        data["source"]["pqn"]["optimizer"] = optimizer
        params = parse(Params, data, "params.yaml: ")
        ckpt = Checkpointer("t", {"run": name}, root=tmp_path)
        return train_pqn(params.source, params.env, 0, seed_everything(0), torch.device("cpu"), ckpt,
                         progress=False).net

    first, again, adam = run("a"), run("b"), run("c", "adam")
    assert first.arch["norm"] == "channels" and isinstance(first.features[1], ChannelLayerNorm)
    torch.testing.assert_close(_weights(first), _weights(again), rtol=0, atol=0)
    assert (_weights(first) - _weights(adam)).abs().max() > 1e-4


class _StopAt:
    """Envs that raise KeyboardInterrupt (a Ctrl-C) at their `at`-th step."""

    def __init__(self, envs, at: int):
        self._envs, self._left = envs, at

    def __getattr__(self, name):
        return getattr(self._envs, name)

    def step(self, actions):
        self._left -= 1
        if self._left == 0:
            raise KeyboardInterrupt
        return self._envs.step(actions)


def test_a_dqn_run_interrupted_mid_chunk_resumes_at_that_chunk_and_ends_as_an_uninterrupted_one(
        tmp_path, capsys):
    """The checkpoint holds the state at the end of the last finished chunk, with that chunk's
    number (not the game-over flag): the very network a run of that many chunks ends with. The
    resumed run replays the chunk it was in and plays the same steps, with the same curve points,
    as a run never interrupted (its games differ: the emulators and the replay memory are not
    saved)."""
    params = _params(algo="dqn", total_steps=3000, curve_every=1000, checkpoint_seconds=1e6)
    cpu = torch.device("cpu")
    one_chunk = train_dqn(_params(algo="dqn", total_steps=1000, curve_every=1000).source, params.env, 0,
                          seed_everything(0), cpu, Checkpointer("one", {}, root=tmp_path), progress=False)
    whole = train_dqn(params.source, params.env, 0, seed_everything(0), cpu,
                      Checkpointer("whole", {}, root=tmp_path), progress=False)
    ckpt = Checkpointer("cut", {}, root=tmp_path)
    with pytest.raises(KeyboardInterrupt):
        train_dqn(params.source, params.env, 0, seed_everything(0), cpu, ckpt, progress=False,
                  wrap_envs=lambda envs: _StopAt(envs, 1500))
    saved = ckpt.load()
    assert type(saved["chunk"]) is int and saved["chunk"] == 1
    for name, w in one_chunk.net.state_dict().items():
        torch.testing.assert_close(saved["net"][name], w, rtol=0, atol=0)
    capsys.readouterr()
    resumed = train_dqn(params.source, params.env, 0, seed_everything(0), cpu, ckpt, progress=False)
    assert "resuming from checkpoint at step 1000" in capsys.readouterr().err
    assert resumed.log.steps == whole.log.steps == 3000
    assert [p["step"] for p in resumed.log.curve] == [p["step"] for p in whole.log.curve]
