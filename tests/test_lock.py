"""dvc.lock records what is committed: every stage of dvc.yaml, the md5 of each code dep and each
params value as they are now, so that a fresh clone reruns nothing it has pulled (no stage runs)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str) -> dict:
    return yaml.safe_load((ROOT / name).read_text())


def _outputs(dvc: dict) -> set[str]:
    return {next(iter(o)) if isinstance(o, dict) else o for st in dvc["stages"].values()
            for kind in ("outs", "metrics", "plots") for o in st.get(kind, [])}


def _value(tree: dict, dotted: str):
    for key in dotted.split("."):
        tree = tree[key]
    return tree


def test_the_lock_matches_the_committed_code_and_params():
    dvc, lock, params = _load("dvc.yaml"), _load("dvc.lock"), _load("params.yaml")
    outs = _outputs(dvc)
    assert set(lock["stages"]) == set(dvc["stages"])
    stale = []
    for name, stage in dvc["stages"].items():
        locked = lock["stages"][name]
        deps = {d["path"]: d for d in locked.get("deps", [])}
        if set(deps) != set(stage.get("deps", [])):
            stale.append(f"{name}: deps {sorted(set(deps) ^ set(stage.get('deps', [])))}")
        for path, dep in deps.items():
            if path in outs or any(path.startswith(o.rstrip("/") + "/") for o in outs):
                continue
            if hashlib.md5((ROOT / path).read_bytes()).hexdigest() != dep["md5"]:
                stale.append(f"{name}: {path} changed")
        recorded = locked.get("params", {}).get("params.yaml", {})
        if set(recorded) != set(stage.get("params", [])):
            stale.append(f"{name}: params {sorted(set(recorded) ^ set(stage.get('params', [])))}")
        stale += [f"{name}: param {k}" for k, v in recorded.items() if _value(params, k) != v]
    assert not stale, "dvc.lock is stale (rerun or `dvc commit`, docs/reproduce.md): " + "; ".join(stale)
