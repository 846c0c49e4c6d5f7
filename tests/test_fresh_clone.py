"""A fresh clone of the committed repository: `dvc pull` from the bundled remote leaves nothing to
do, and a lambda change reruns only what follows the correspondence (no stage runs here)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
import yaml
from conftest import ROOT, run
from test_pipeline import _ran

# What a change of lambda may rerun: never Q_S, the memories, F_S or the naive and scratch arms.
DOWNSTREAM = {"learn_correspondence", "evaluate", "finetune_transfer", "compare_finetune", "report"}


@pytest.fixture
def clone(tmp_path: Path) -> Path:
    """The committed main of this repository, cloned as a user would."""
    dst = tmp_path / "clone"
    run(["git", "clone", "-q", str(ROOT), str(dst)], tmp_path)
    return dst


@pytest.mark.slow
def test_pull_leaves_nothing_to_do_and_a_lambda_change_reruns_only_what_follows(clone: Path):
    start = time.perf_counter()
    run(["dvc", "pull", "-q"], clone, timeout=300)
    status = run(["dvc", "status", "--json"], clone)
    seconds = time.perf_counter() - start
    assert json.loads(status.stdout or "{}") == {}, status.stdout
    assert seconds < 120, f"pull and status took {seconds:.0f} s"
    assert (clone / "models/q_source.pt").stat().st_size > 0

    params = yaml.safe_load((clone / "params.yaml").read_text())
    params["lambda_q"] = 1.0
    (clone / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    changed = set(json.loads(run(["dvc", "status", "--json"], clone).stdout))
    would_run = set(_ran(run(["dvc", "repro", "--dry"], clone).stdout))
    assert "learn_correspondence" in changed and "learn_correspondence" in would_run
    assert changed <= DOWNSTREAM and would_run <= DOWNSTREAM, (changed, would_run)
