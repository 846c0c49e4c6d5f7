"""The same seed gives the same metrics, stage for stage; another seed gives others. CPU, torch's
default threads for this machine, the same package versions (docs/reproduce.md: Determinism).

Metrics are compared to a relative 1e-4: they are rounded to 6 decimals, and a last-bit difference in
a threaded float sum, which happens now and then between two runs of the same code, can move a
rounded figure across a rounding boundary (measured: a final loss_q of 0.025493 against 0.025494)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml
from conftest import run

TIMING = ("seconds", "steps_per_second", "wall_seconds", "train_seconds")


def _figures(repo: Path) -> dict[str, object]:
    """Every metrics file with its timing keys dropped."""
    out = {}
    for path in sorted((repo / "metrics").glob("*.json")):
        data = json.loads(path.read_text())
        out[path.name] = {k: v for k, v in data.items() if not any(t in k for t in TIMING)}
    return out


def _close(value: object) -> object:
    """`value` with every float wrapped in pytest.approx, nested lists and dicts kept."""
    if isinstance(value, dict):
        return {k: _close(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_close(v) for v in value]
    if isinstance(value, float):
        return pytest.approx(value, rel=1e-4, abs=1e-6)
    return value


def _copy_with_seed(repo: Path, dst: Path, seed: int) -> Path:
    shutil.copytree(repo, dst)  # before any run: no outputs, no cache
    params = yaml.safe_load((dst / "params.yaml").read_text())
    params["seed"] = seed
    (dst / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    return dst


def test_same_seed_same_metrics_other_seed_other_metrics(repo: Path, tmp_path: Path):
    twin = _copy_with_seed(repo, tmp_path / "twin", 0)
    other = _copy_with_seed(repo, tmp_path / "other", 1)
    figures = []
    runs = ((repo, "learn_correspondence"), (twin, "learn_correspondence"), (other, "train_env_model"))
    for r, last in runs:
        run(["dvc", "repro", last], r)
        figures.append(_figures(r))
    assert figures[1] == _close(figures[0])
    assert "correspondence.json" in figures[0] and "env_model.json" in figures[2]
    # At tiny sizes every agent loses 0-21, so scores match; the learned models do not.
    assert figures[0]["env_model.json"] != figures[2]["env_model.json"]
