"""The benchmark's learning rate: measured on a real run, with where its time went."""

import dataclasses

from conftest import ROOT

from ktrl.benchmark import learning_steps_per_second
from ktrl.presets import preset_params


def test_learning_rate_comes_with_the_split_of_the_loop_between_its_phases():
    params = preset_params("cartpole", ROOT / "params.yaml")
    small = dataclasses.replace(params.source.pqn, num_envs=4, rollout_steps=8)
    params = dataclasses.replace(params, source=dataclasses.replace(params.source, pqn=small))
    rate = learning_steps_per_second(params, "pqn", 0.5)
    assert rate.steps_per_second > 0
    assert set(rate.shares) == {"env", "act", "learn"}
    assert all(share > 0 for share in rate.shares.values()) and abs(sum(rate.shares.values()) - 1.0) < 1e-9
    assert rate.split().startswith("env ") and rate.split().count("%") == 3


def test_one_update_is_timed_in_either_layout_for_frames_and_for_vector_states():
    from ktrl.benchmark import update_milliseconds
    from ktrl.params import load_params

    for params in (load_params(ROOT / "params.yaml"), preset_params("cartpole", ROOT / "params.yaml")):
        for channels_last in (False, True):
            assert 0 < update_milliseconds(params, channels_last, False, 0.1) < 10_000


def test_a_rate_counts_the_units_each_call_reports_and_leaves_the_warmup_untimed():
    import time

    from ktrl.benchmark import per_second

    calls = []

    def step() -> int:
        calls.append(None)
        time.sleep(0.01)
        return 1000 if len(calls) <= 2 else 1  # the two warmup calls report many units

    rate = per_second(step, 0.05, warmup=2)
    assert len(calls) >= 3
    assert 0 < rate <= 100  # one unit per call of at least 10 ms: the warmup's units are not counted


def test_out_keeps_the_command_and_every_printed_line_as_a_record(tmp_path, monkeypatch, capsys):
    from ktrl import benchmark

    def lines(args):
        print(f"machine: a test, only {args.only}")
        print("env only,   1 envs, random actions :     1000 agent steps/s")

    monkeypatch.setattr(benchmark, "run", lines)
    out = tmp_path / "records" / "bench.txt"
    benchmark.main(["--only", "learning", "--seconds", "2", "--out", str(out)])
    record = out.read_text().splitlines()
    assert record[0] == f"$ python -m ktrl.benchmark --only learning --seconds 2 --out {out}"
    assert record[1:3] == ["machine: a test, only learning", "env only,   1 envs, random actions :     1000 "
                                                                  "agent steps/s"]
    assert record[3].endswith(" s in all)") and len(record) == 4
    assert capsys.readouterr().out.splitlines() == record[1:]
