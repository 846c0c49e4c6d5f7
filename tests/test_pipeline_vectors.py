"""End to end on vector states: the real DVC pipeline on CartPole-v1 with a signed permutation of
the state as the target, the `cartpole` preset as it is (the experiment itself: about 2 minutes
here), in a temporary copy of the repository. Transfer must really work."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import yaml
from conftest import read_json, run
from deps_trace import missing_deps, traced_env
from test_pipeline import STAGES, _ran

from ktrl.formats.vectors.envs import vector_map
from ktrl.memory import read_memory
from ktrl.presets import PRESETS, apply


def test_cartpole_pipeline_transfers_through_a_signed_permutation(repo: Path, tmp_path: Path):
    # The preset on the real params.yaml (its real sizes, not the copy's tiny ones), on the CPU.
    base = yaml.safe_load((Path(__file__).resolve().parents[1] / "params.yaml").read_text())
    params = apply(base, {**PRESETS["cartpole"], "device": "cpu"})
    (repo / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    run(["git", "commit", "-qam", "cartpole"], repo)
    start = time.perf_counter()
    out = run(["dvc", "repro"], repo, timeout=900, env=traced_env(tmp_path / "trace"))
    seconds = time.perf_counter() - start
    print(f"cartpole pipeline (traced): {seconds:.0f} s")
    assert _ran(out.stdout) == STAGES
    assert missing_deps(repo, tmp_path / "trace") == {}, "dvc.yaml lacks deps the stages execute"

    _, attrs = read_memory(repo / "data/memories/target.zarr")
    assert attrs["state_format"] == "vectors" and attrs["transform"] == "signed_permutation"
    assert attrs["target_map"]["matrix"] == vector_map("signed_permutation", 4, 0).matrix.tolist()
    env_model = read_json(repo / "metrics/env_model.json")
    assert env_model["val_l1"] < 0.1 * env_model["copy_baseline_val_l1"]

    ev = read_json(repo / "metrics/evaluate.json")
    assert ev["source_mean_reward"] >= 450  # CartPole-v1 caps a game at 500
    assert ev["transfer_mean_reward"] >= 0.9 * ev["source_mean_reward"]
    assert ev["transfer_mean_reward"] >= 5 * ev["random_mean_reward"]
    assert ev["no_correspondence_mean_reward"] < 0.5 * ev["source_mean_reward"]

    corr = read_json(repo / "metrics/correspondence.json")
    assert "generator" not in corr and corr["composite_max_abs_error"] < 1.5
    assert sorted(p.name for p in (repo / "metrics/figures/correspondence_strips").iterdir())
    ft = read_json(repo / "metrics/finetune.json")
    assert ft["first_window_reward_transfer"] > ft["first_window_reward_scratch"]
    assert np.isfinite(ft["final_window_reward_transfer"])
