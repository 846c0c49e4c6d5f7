"""What the report reads: the default run's metrics, and every named DVC experiment snapshotted
into metrics/experiments/<name>.json from its commit (git, or the DVC cache through its dvc.lock)."""

from __future__ import annotations

import csv
import json
import subprocess
from pathlib import Path
from typing import Any

import dvc.api
import yaml

from ktrl.errors import KtError
from ktrl.io import atomic_path, write_json

METRICS = Path("metrics")
EXPERIMENTS = METRICS / "experiments"
FIGURES = METRICS / "figures" / "report"  # the stage's output
EXPERIMENT_FIGURES = METRICS / "figures" / "experiments"  # written by collect, committed with git
PARAM_KEYS = ("env.game", "lambda_cyc", "lambda_q", "lambda_m", "target.transform",
              "correspondence.generator", "correspondence.steps")
METRIC_FILES = ("metrics/correspondence.json", "metrics/evaluate.json", "metrics/finetune.json")
STRIPS = "metrics/figures/correspondence_strips"
G_TARGET = "models/g_target.pt"
Q_SOURCE = "models/q_source.pt"
ARMS = (("transfer", "Q_S∘C, C fixed (transfer)", "tab:green"),
        ("naive", "Q_S without C (naive fine-tune)", "tab:orange"), ("scratch", "from scratch", "tab:gray"))


def read_csv(path: Path) -> list[dict[str, float]]:
    if not path.is_file():
        return []
    with path.open() as fh:
        return [{k: float(v) if v not in ("", "nan", "None") else float("nan") for k, v in row.items()}
                for row in csv.DictReader(fh)]


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _git_show(root: Path, rev: str, path: str) -> str:
    """A file as the commit `rev` holds it: from git, or from the DVC cache where it is a cached
    output of that commit's dvc.lock ("" if neither holds it)."""
    proc = subprocess.run(["git", "show", f"{rev}:{path}"], cwd=root, capture_output=True, text=True)
    if proc.returncode == 0:
        return proc.stdout
    data = _dvc_read(root, rev, path)
    return data.decode() if data is not None else ""


def _dvc_read(root: Path, rev: str, path: str) -> bytes | None:
    """A cached output as the commit `rev` made it, from the local DVC cache (None if absent)."""
    try:
        return dvc.api.read(path, repo=str(root), rev=rev, mode="rb")
    except Exception:  # not an output at rev, or not in the cache: the caller has nothing to read
        return None


def _git_csv(root: Path, rev: str, path: str) -> list[dict[str, str]]:
    """The rows of a CSV file as an experiment's commit holds it (none if it holds none)."""
    text = _git_show(root, rev, path)
    return list(csv.DictReader(text.splitlines())) if text else []


def _git_json(root: Path, rev: str, path: str) -> Any:
    """A JSON file as an experiment's commit holds it, whole (None if it holds none): `dvc exp show`
    leaves out the metrics that are lists, such as a learned affine matrix."""
    text = _git_show(root, rev, path)
    return json.loads(text) if text.strip() else None


def _params_of(data: dict[str, Any]) -> dict[str, Any]:
    return _flat((data.get("params") or {}).get("params.yaml", {}).get("data", {}))


def _lock_md5(root: Path, rev: str, stage: str, kind: str, path: str) -> str | None:
    """The md5 that the dvc.lock of commit `rev` records for `path` among `stage`'s `kind` (outs
    or deps); None where it records none."""
    stages = (yaml.safe_load(_git_show(root, rev, "dvc.lock")) or {}).get("stages", {})
    entries = stages.get(stage, {}).get(kind, [])
    return next((e.get("md5") for e in entries if e.get("path") == path), None)


def made_from_its_own(root: Path, rev: str, producer: str, path: str, consumer: str) -> bool:
    """Whether, at commit `rev`, `consumer` ran on the `path` that `producer` made there. An
    experiment that reruns `producer` alone carries its baseline's later metrics, which belong to
    another `path`; dvc.lock tells them apart."""
    made = _lock_md5(root, rev, producer, "outs", path)
    return made is not None and made == _lock_md5(root, rev, consumer, "deps", path)


def uses_its_own_g_t(root: Path, rev: str, consumer: str) -> bool:
    """Whether `consumer`'s metrics at `rev` were made from that commit's G_T: an experiment run up
    to `evaluate` carries its baseline's fine-tuning, one run to `compare_finetune` its baseline's
    `evaluate`."""
    return made_from_its_own(root, rev, "learn_correspondence", G_TARGET, consumer)


def source_ran(root: Path, rev: str) -> bool:
    """Whether the experiment at `rev` learnt its own Q_S (its commit's train_source output differs
    from its baseline's, the commit's parent)."""
    made = _lock_md5(root, rev, "train_source", "outs", Q_SOURCE)
    return made is not None and made != _lock_md5(root, f"{rev}^", "train_source", "outs", Q_SOURCE)


def ran_nothing(root: Path, rev: str) -> bool:
    """Whether the experiment at `rev` finished no stage: its dvc.lock is its baseline's (the
    commit's parent), as a run stopped in its first changed stage leaves it. Its outputs are the
    baseline's, not the experiment's."""
    return _git_show(root, rev, "dvc.lock") == _git_show(root, f"{rev}^", "dvc.lock")


def _experiment_metrics(root: Path, rev: str, shown: dict[str, Any]
                        ) -> tuple[dict[str, Any], bool, bool]:
    """An experiment's METRIC_FILES (None where a file is not its own run's), whether it ran
    train_source, and whether its correspondence used that Q_S."""
    metrics = {f: _git_json(root, rev, f) or shown.get(f, {}).get("data") for f in METRIC_FILES}
    for f, consumer in (("metrics/evaluate.json", "evaluate"),
                        ("metrics/finetune.json", "finetune_transfer")):
        if not uses_its_own_g_t(root, rev, consumer):
            metrics[f] = None
    ran = source_ran(root, rev)
    # A new Q_S that the correspondence did not use: its metrics are the baseline's.
    own_corr = not ran or made_from_its_own(root, rev, "train_source", Q_SOURCE, "learn_correspondence")
    if not own_corr:
        metrics = dict.fromkeys(METRIC_FILES)
    return metrics, ran, own_corr


def _copy_strip(root: Path, rev: str, step: int, dst: Path) -> None:
    """The strip the experiment drew at `step`, from git or the DVC cache, to `dst` (nothing if
    neither has it)."""
    path = f"{STRIPS}/step_{step:06d}.png"
    png = (subprocess.run(["git", "show", f"{rev}:{path}"], cwd=root, capture_output=True).stdout
           or _dvc_read(root, rev, path))
    if png:
        with atomic_path(dst) as tmp:
            tmp.write_bytes(png)


def collect_experiments(root: Path = Path("."), rev: str | None = None, out: Path | None = None,
                        names: set[str] | None = None) -> list[str]:
    """Write metrics/experiments/<name>.json under `out` (default: `root`) for every named
    experiment of `root`'s current commit (or of `rev`, for experiments based on an earlier
    commit; only those in `names`, when given): the params of PARAM_KEYS and every other one that
    the experiment changed from its baseline, all its params (`full_params`), the commit it ran on
    (`main_rev`) and its metrics. An experiment that finished no stage is left out."""
    out = root if out is None else out
    cmd = ["dvc", "exp", "show", "--json"] + (["--rev", rev] if rev else [])
    proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
    if proc.returncode != 0:
        raise KtError(f"dvc exp show failed: {proc.stderr.strip().splitlines()[-1] if proc.stderr else ''}")
    collected = []
    for row in json.loads(proc.stdout):
        baseline = _params_of(row.get("data") or {})
        for exp in row.get("experiments") or []:
            for rev in exp.get("revs", []):
                name, data = rev.get("name"), rev.get("data") or {}
                if not name or (names is not None and name not in names) or ran_nothing(root, rev["rev"]):
                    continue
                params = _params_of(data)
                changed = {k: v for k, v in params.items() if k not in PARAM_KEYS and baseline.get(k) != v}
                metrics, ran, own_corr = _experiment_metrics(root, rev["rev"], data.get("metrics") or {})
                write_json(out / EXPERIMENTS / f"{name}.json", {
                    "name": name, "rev": rev["rev"], "main_rev": row.get("rev"),
                    "params": {**{k: params.get(k) for k in PARAM_KEYS}, **changed},
                    "full_params": params,
                    "source": _git_json(root, rev["rev"], "metrics/source.json"),
                    "source_ran": ran,
                    "source_curve": (_git_csv(root, rev["rev"], "metrics/plots/source_curve.csv")
                                     if ran else []),
                    "correspondence": metrics["metrics/correspondence.json"],
                    "evaluate": metrics["metrics/evaluate.json"],
                    "finetune": metrics["metrics/finetune.json"],
                    "eval_curve": (_git_csv(root, rev["rev"], "metrics/plots/correspondence_eval.csv")
                                   if own_corr else []),
                    "finetune_curves": {arm: _git_csv(root, rev["rev"], f"metrics/plots/finetune_{arm}.csv")
                                        for arm, _, _ in ARMS} if metrics["metrics/finetune.json"] else {}})
                best = (metrics["metrics/correspondence.json"] or {}).get("best_step")
                if best is not None:  # the picture of the kept G_T, as the experiment drew it
                    _copy_strip(root, rev["rev"], best, out / EXPERIMENT_FIGURES / f"{name}_best_g_t.png")
                collected.append(name)
    return collected


def default_params() -> dict[str, Any]:
    """params.yaml, flat: the value of every key an experiment's record leaves out (it records only
    the keys it changed)."""
    return _flat(yaml.safe_load(Path("params.yaml").read_text()))


def default_game() -> str:
    """params.yaml's env.game; pong where it names none (as every run before the key existed)."""
    return str(default_params().get("env.game") or "pong")


def game_of(params: dict[str, Any]) -> str:
    """A run's env.game: its own, else params.yaml's."""
    return str(params.get("env.game") or default_game())


def of_default_game(params: dict[str, Any]) -> bool:
    """Whether a run plays params.yaml's game: such runs share the report's figures and tables;
    a run of another game gets its own."""
    return game_of(params) == default_game()


def load_rows() -> list[dict[str, Any]]:
    """The default run (from metrics/ and params.yaml) and every collected experiment."""
    rows = []
    params = default_params()
    corr, ev = (json.loads(p.read_text()) if p.is_file() else None
                for p in (METRICS / "correspondence.json", METRICS / "evaluate.json"))
    source = METRICS / "source.json"
    if corr:
        rows.append({"name": "default (dvc repro)", "params": {k: params.get(k) for k in PARAM_KEYS},
                     "full_params": params,
                     "source": json.loads(source.read_text()) if source.is_file() else None,
                     "source_ran": source.is_file(),
                     "source_curve": read_csv(METRICS / "plots/source_curve.csv"),
                     "correspondence": corr, "evaluate": ev,
                     "eval_curve": read_csv(METRICS / "plots/correspondence_eval.csv")})
    for path in sorted(EXPERIMENTS.glob("*.json")):
        rows.append(json.loads(path.read_text()))
    return rows
