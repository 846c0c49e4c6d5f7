"""End to end: real DVC runs of the pipeline in a temporary copy of the repository, real Pong."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import read_json, run
from deps_trace import missing_deps, traced_env
from PIL import Image

from ktrl.memory import read_memory
from ktrl.presets import apply
from ktrl.seeds import MEMORY_SOURCE, MEMORY_TARGET, SOURCE_TEST, TEST

STAGES = ["train_source", "collect_source_memory", "collect_target_memory", "train_env_model",
          "learn_correspondence", "evaluate", "finetune_transfer", "finetune_naive", "finetune_scratch",
          "compare_finetune", "report"]
# What a lambda changes: the correspondence and what is downstream of it, never the baselines.
# (compare_finetune reruns only when the transfer curve changed: at tiny sizes no game ends.)
LAMBDA_STAGES = ["learn_correspondence", "evaluate", "finetune_transfer"]
LAMBDA_RUNS = ([*LAMBDA_STAGES, "report"], [*LAMBDA_STAGES, "compare_finetune", "report"])


def _set_params(repo: Path, overrides: dict) -> None:
    """Set dotted keys of the copy's params.yaml (an unknown key is refused)."""
    path = repo / "params.yaml"
    path.write_text(yaml.safe_dump(apply(yaml.safe_load(path.read_text()), overrides), sort_keys=False))


def _ran(stdout: str) -> list[str]:
    return [line.split("'")[1] for line in stdout.splitlines() if line.startswith("Running stage")]


def _kill_after_first_checkpoint(repo: Path, cmd: list[str], stage: str) -> None:
    """Run a stage's command and SIGKILL it (with its children) once its first checkpoint is on
    disk."""
    proc = subprocess.Popen([sys.executable, *cmd], cwd=repo, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env={**os.environ, "DVC_NO_ANALYTICS": "1"},
                            start_new_session=True)
    deadline = time.time() + 300
    found = False
    while time.time() < deadline and proc.poll() is None:
        if list((repo / ".checkpoints").glob(f"{stage}-*/state.pt")):
            time.sleep(0.5)
            found = True
            break
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert found, f"{stage}: no checkpoint appeared"


def _resumed_at(out: subprocess.CompletedProcess, word: str) -> int:
    """The step (or epoch) a rerun says it resumed from."""
    lines = [line for line in out.stderr.splitlines() + out.stdout.splitlines() if "resuming" in line]
    assert lines, out.stderr
    return int(lines[0].split(f"{word} ")[1].split()[0])


def test_repro_then_noop_then_lambda_experiment(repo: Path, tmp_path: Path):
    # As `make repro` runs it: through the stage timer, which passes DVC's output on; each stage
    # traced, so that a file it executes and dvc.yaml does not list as its dep fails the test.
    first = run([sys.executable, "-m", "ktrl.stage_times", "metrics/repro_times", "--ceiling-seconds",
                 "0.5", "--", "dvc", "repro"], repo, env=traced_env(tmp_path / "trace"))
    assert _ran(first.stdout) == STAGES
    assert missing_deps(repo, tmp_path / "trace") == {}, "dvc.yaml lacks deps the stages execute"
    times = read_json(repo / "metrics/repro_times.json")
    assert [s["stage"] for s in times["stages"]] == STAGES
    assert all(s["seconds"] > 0 for s in times["stages"]) and times["env_ceiling_steps_per_second"] > 0
    assert times["total_seconds"] == pytest.approx(sum(s["seconds"] for s in times["stages"]), abs=0.2)
    source = read_json(repo / "metrics/source.json")
    for key in ("eval_mean_reward", "eval_games", "env_steps", "wall_seconds"):
        assert key in source
    assert source["eval_games"] == 20 and source["env_steps"] >= 1024 and "algo" not in source
    assert source["test_seed"] == SOURCE_TEST.seed(0)  # games that neither trained nor stopped Q_S
    src, src_attrs = read_memory(repo / "data/memories/source.zarr")
    tgt, tgt_attrs = read_memory(repo / "data/memories/target.zarr")
    assert len(src.action) == len(tgt.action) == 200
    assert src_attrs["policy"] == "q_source_epsilon_greedy" and tgt_attrs["policy"] == "uniform_random"
    assert tgt_attrs["transform"] == "rot90" and src_attrs["transform"] == "identity"
    assert (src_attrs["env_seed"], tgt_attrs["env_seed"]) == (MEMORY_SOURCE.seed(0), MEMORY_TARGET.seed(0))
    mem = {**read_json(repo / "metrics/source_memory.json"), **read_json(repo / "metrics/target_memory.json")}
    assert mem["source_transitions"] == mem["target_transitions"] == 200
    assert 0 < mem["source_bytes"] < 100e6 and 0 < mem["target_bytes"] < 100e6
    curve = (repo / "metrics/plots/source_curve.csv").read_text().splitlines()
    assert curve[0].startswith("step,") and len(curve) == 1 + 4

    corr = read_json(repo / "metrics/correspondence.json")
    for key in ("best_eval_reward", "best_step", "wall_seconds", "angle_degrees", "final_loss_gan",
                "final_loss_cyc", "final_loss_q", "final_loss_m"):
        assert key in corr
    assert len(list((repo / "metrics/figures/correspondence_strips").glob("step_*.png"))) == 2
    env_model = read_json(repo / "metrics/env_model.json")
    assert {"val_l1", "copy_baseline_val_l1", "action_sensitivity_l1"} <= set(env_model)

    evaluation = read_json(repo / "metrics/evaluate.json")
    for key in ("transfer_mean_reward", "transfer_ci95", "random_mean_reward",
                "no_correspondence_mean_reward", "source_mean_reward", "games", "transfer_ratio"):
        assert key in evaluation
    assert evaluation["games"] == 2 and evaluation["test_seed"] == TEST.seed(0)
    comparison = read_json(repo / "metrics/finetune.json")
    for key in ("threshold", "steps_to_threshold_transfer", "steps_to_threshold_scratch",
                "steps_to_threshold_naive", "training_time_reduction"):
        assert key in comparison
    for arm in ("transfer", "naive", "scratch"):
        assert read_json(repo / f"metrics/finetune_{arm}.json")["env_steps"] == 512
    # The report stage: figures, tables and a GIF of the transferred agent, and each stage's log.
    figures = repo / "metrics/figures/report"
    # (no fine-tuning figure: at tiny sizes no fine-tuning game ends, so its curves are empty)
    written = {p.name for p in figures.iterdir()}
    assert {"correspondence_eval.png", "source_curve.png", "transfer.gif"} <= written
    with Image.open(figures / "transfer.gif") as gif:
        assert gif.n_frames >= 2
    assert "| default (dvc repro) | pong | rot90 |" in (repo / "metrics/results.md").read_text()
    for stage in ("train_source", "collect_source_memory", "evaluate", "report"):
        log = (repo / "metrics/logs" / f"{stage}.log").read_bytes()
        assert log.startswith(b"== ") and b"\r" not in log

    second = run(["dvc", "repro"], repo)
    assert _ran(second.stdout) == []

    run(["git", "add", "-A"], repo)
    run(["git", "commit", "-qm", "run"], repo)
    # The artifacts travel through a DVC remote: a fresh clone pulls them and has nothing to run,
    # and a lambda would rerun only the correspondence and what is downstream of it.
    run(["dvc", "remote", "add", "-d", "shared", str(repo.parent / "dvc-remote")], repo)
    run(["git", "commit", "-qm", "remote", ".dvc/config"], repo)
    run(["dvc", "push", "-q"], repo)
    clone = repo.parent / "clone"
    run(["git", "clone", "-q", str(repo), str(clone)], repo.parent)
    run(["dvc", "pull", "-q"], clone)
    assert json.loads(run(["dvc", "status", "--json"], clone).stdout) == {}
    _set_params(clone, {"lambda_q": 1})
    # A dry run names the stages whose own deps changed: nothing upstream of the lambdas (the
    # report reads them for its table).
    assert _ran(run(["dvc", "repro", "--dry"], clone).stdout) == ["learn_correspondence", "report"]
    # Two lambda values as experiments: the correspondence's figures differ, upstream ones do not.
    # (The ResNet generator: with one angle, Adam's normalised steps hide the lambdas for 6 steps.)
    resnet = ["-S", "correspondence.generator=resnet"]
    exp_a = run(["dvc", "exp", "run", "-n", "q1", "-S", "lambda_q=1", *resnet], repo)
    assert _ran(exp_a.stdout) in LAMBDA_RUNS
    run(["git", "checkout", "--", "params.yaml", "dvc.lock", "metrics"], repo)
    run(["dvc", "checkout", "-q"], repo)
    exp_b = run(["dvc", "exp", "run", "-n", "m0", "-S", "lambda_m=0", *resnet], repo)
    assert _ran(exp_b.stdout) in LAMBDA_RUNS
    shown = json.loads(run(["dvc", "exp", "show", "--json"], repo).stdout)
    exps = {e["name"]: e["data"]["metrics"] for row in shown for e in row.get("experiments") or []
            for e in e.get("revs", [])}
    assert {"q1", "m0"} <= set(exps)
    corr = {n: exps[n]["metrics/correspondence.json"]["data"] for n in ("q1", "m0")}
    losses = [f"final_loss_{t}" for t in ("gan", "cyc", "q", "m", "d")]
    assert [corr["q1"][k] for k in losses] != [corr["m0"][k] for k in losses]
    for upstream in ("metrics/source.json", "metrics/env_model.json", "metrics/finetune_scratch.json"):
        assert exps["q1"][upstream]["data"] == exps["m0"][upstream]["data"]

    # The target memory does not depend on Q_S: changing the source agent does not recollect it.
    _set_params(repo, {"source.pqn.lr": 0.0005})
    third = run(["dvc", "repro"], repo)
    rerun = ["train_source", "collect_source_memory", "train_env_model", "learn_correspondence",
             "evaluate", "finetune_transfer", "finetune_naive", "finetune_scratch"]
    assert _ran(third.stdout) in ([*rerun, "report"], [*rerun, "compare_finetune", "report"])


def test_killed_training_resumes_from_its_checkpoint(repo: Path):
    _set_params(repo, {"source.total_steps": 6144})
    _kill_after_first_checkpoint(repo, ["stages/train_source.py", "--model", "models/q_source.pt",
                                        "--metrics", "metrics/source.json",
                                        "--curve", "metrics/plots/source_curve.csv"], "train_source")
    assert not (repo / "metrics/source.json").exists()  # nothing half-written
    out = run(["dvc", "repro", "train_source"], repo)
    assert 0 < _resumed_at(out, "step") < 6144
    assert read_json(repo / "metrics/source.json")["env_steps"] == 6144
    assert not list((repo / ".checkpoints").glob("train_source-*"))  # cleared once outputs exist


def test_bad_input_one_line_nonzero_no_output(repo: Path):
    _set_params(repo, {"env.game": "pongg"})
    cmd = [sys.executable, "stages/train_source.py", "--model", "models/q.pt", "--metrics",
           "metrics/s.json", "--curve", "metrics/c.csv"]
    out = run(cmd, repo, check=False)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1] == ("error: params.yaml: env.game: unknown game 'pongg' "
                                                   "(did you mean pong?)")
    assert not (repo / "models").exists()
    # Nothing but the stage's log, which ends with the same line.
    assert [p.name for p in (repo / "metrics").iterdir()] == ["logs"]
    log = (repo / "metrics/logs/train_source.log").read_text().splitlines()
    assert log[-1] == out.stderr.strip().splitlines()[-1]

    _set_params(repo, {"env.game": "pong", "memory.transitions": 0})
    out = run([sys.executable, "stages/collect_memory.py", "--role", "target", "--out", "data/t.zarr",
               "--metrics", "metrics/t.json"], repo, check=False)
    assert out.returncode == 2 and "memory.transitions: must be >= 1, got 0" in out.stderr
    assert not (repo / "data" / "t.zarr").exists()

    _set_params(repo, {"memory.transitions": 10})
    out = run([sys.executable, "stages/collect_memory.py", "--role", "source", "--model", "models/none.pt",
               "--out", "data/s.zarr", "--metrics", "metrics/s.json"], repo, check=False)
    assert out.returncode == 2 and "models/none.pt: model file not found" in out.stderr
    assert not (repo / "data" / "s.zarr").exists()

    # A Q_S of 4 actions on 6-action Pong, and one made for another game: refused before any play.
    from ktrl.formats.frames.networks import QNetwork
    from ktrl.formats.registry import save_qnetwork

    (repo / "models").mkdir()
    save_qnetwork(repo / "models/q4.pt", QNetwork(4, 0.25), {"game": "pong"})
    save_qnetwork(repo / "models/qb.pt", QNetwork(6, 0.25), {"game": "breakout"})
    refusals = (("models/q4.pt", "models/q4.pt: has 4 actions, env.game 'pong' has 6"),
                ("models/qb.pt", "models/qb.pt: made for env.game 'breakout', the params have 'pong'"))
    for model, message in refusals:
        out = run([sys.executable, "stages/evaluate.py", "--q-source", model, "--g-target", "models/g.pt",
                   "--metrics", "metrics/e.json"], repo, check=False)
        assert out.returncode == 2 and out.stderr.strip().splitlines()[-1] == f"error: {message}"
    assert not (repo / "metrics" / "e.json").exists()


def test_killed_correspondence_resumes_from_its_checkpoint(repo: Path):
    run(["dvc", "repro", "train_env_model", "collect_target_memory"], repo)
    _set_params(repo, {"correspondence.steps": 200, "correspondence.eval_every": 100})
    _kill_after_first_checkpoint(repo, [
        "stages/learn_correspondence.py", "--q-source", "models/q_source.pt",
        "--env-model", "models/env_model.pt", "--source-memory", "data/memories/source.zarr",
        "--target-memory", "data/memories/target.zarr", "--model", "models/g_target.pt",
        "--metrics", "metrics/correspondence.json", "--eval-curve", "metrics/plots/correspondence_eval.csv",
        "--loss-curve", "metrics/plots/correspondence_losses.csv",
        "--strips", "metrics/figures/correspondence_strips"], "learn_correspondence")
    assert not (repo / "metrics/correspondence.json").exists()
    out = run(["dvc", "repro", "learn_correspondence"], repo)
    assert 0 < _resumed_at(out, "step") < 200
    assert read_json(repo / "metrics/correspondence.json")["steps"] == 200


def _sigint_as_in_a_terminal() -> None:
    """In the child before it starts: SIGINT delivered and at its default, as in a shell with job
    control. A child inherits an ignored or blocked SIGINT from its parent, and Python then never
    raises KeyboardInterrupt: inside the whole suite train_source went on after three SIGINTs."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def test_ctrl_c_saves_a_checkpoint_and_exits_non_zero(repo: Path):
    # only Ctrl-C saves a checkpoint
    _set_params(repo, {"source.total_steps": 10_000_000, "source.checkpoint_seconds": 1e6})
    cmd = [sys.executable, "stages/train_source.py", "--model", "models/q_source.pt",
           "--metrics", "metrics/source.json", "--curve", "metrics/plots/source_curve.csv"]
    proc = subprocess.Popen(cmd, cwd=repo, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "DVC_NO_ANALYTICS": "1"}, start_new_session=True,
                            preexec_fn=_sigint_as_in_a_terminal)
    # Wait until the progress bar reports a loss (an update has run), however slow the machine.
    os.set_blocking(proc.stderr.fileno(), False)
    seen, deadline = b"", time.time() + 300
    while b"loss=" not in seen and proc.poll() is None and time.time() < deadline:
        try:
            seen += os.read(proc.stderr.fileno(), 65536)
        except BlockingIOError:
            time.sleep(0.2)
    assert proc.poll() is None, seen.decode(errors="replace")
    assert b"loss=" in seen, "no update within 300 s"
    os.set_blocking(proc.stderr.fileno(), True)
    # Ctrl-C again if training goes on after the first (a lost SIGINT); a save takes well under a
    # second, so a minute later the second cannot cut one short.
    for _ in range(3):
        os.killpg(proc.pid, signal.SIGINT)
        try:
            _, rest = proc.communicate(timeout=60)
            break
        except subprocess.TimeoutExpired:
            continue
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise AssertionError("train_source went on after three SIGINTs:\n" + seen.decode(errors="replace"))
    err = (seen + rest).decode(errors="replace")
    assert proc.returncode == 130, err
    assert "interrupted: checkpoint saved" in err
    states = list((repo / ".checkpoints").glob("train_source-*/state.pt"))
    assert len(states) == 1
    import torch

    assert torch.load(states[0], weights_only=False)["update"] > 0
    assert not (repo / "models/q_source.pt").exists() and not (repo / "metrics/source.json").exists()


def test_killed_finetune_resumes_from_its_checkpoint(repo: Path):
    run(["dvc", "repro", "learn_correspondence"], repo)
    _set_params(repo, {"finetune.total_steps": 6144})
    _kill_after_first_checkpoint(repo, [
        "stages/finetune.py", "--arm", "transfer", "--q-source", "models/q_source.pt",
        "--g-target", "models/g_target.pt", "--model", "models/q_finetune_transfer.pt",
        "--metrics", "metrics/finetune_transfer.json", "--curve", "metrics/plots/finetune_transfer.csv"],
        "finetune_transfer")
    assert not (repo / "metrics/finetune_transfer.json").exists()
    out = run(["dvc", "repro", "finetune_transfer"], repo)
    assert 0 < _resumed_at(out, "step") < 6144
    assert read_json(repo / "metrics/finetune_transfer.json")["env_steps"] == 6144


def test_killed_env_model_resumes_from_its_last_epoch(repo: Path):
    run(["dvc", "repro", "collect_source_memory"], repo)
    _set_params(repo, {"env_model.epochs": 40})
    _kill_after_first_checkpoint(repo, [
        "stages/train_env_model.py", "--memory", "data/memories/source.zarr",
        "--model", "models/env_model.pt", "--metrics", "metrics/env_model.json",
        "--strip", "metrics/figures/env_model_strip.png"], "train_env_model")
    assert not (repo / "metrics/env_model.json").exists()
    out = run(["dvc", "repro", "train_env_model"], repo)
    assert 0 < _resumed_at(out, "epoch") < 40
    history = read_json(repo / "metrics/env_model.json")["history"]
    assert [h["epoch"] for h in history] == list(range(1, 41))
