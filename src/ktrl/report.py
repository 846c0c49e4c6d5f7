"""The report: PNG figures and the results tables, from metrics/ and the plot data.

    dvc repro report                the stage (stages/report.py): `render` and the GIF of the
                                    transferred agent, rerun whenever a metric or a model changed
    python -m ktrl.report render    metrics/figures/report/*.png, the results table in
                                    metrics/results.md and the frame experiments' ablation table
                                    in metrics/ablation.md
    python -m ktrl.report readme    the default run's and the headline experiments' rows into
                                    README.md, between its result markers
    python -m ktrl.report           render, then readme
    python -m ktrl.report collect   snapshot every named DVC experiment (`dvc exp show --json`)
                                    into metrics/experiments/<name>.json, committed with git
                                    (--repo DIR: the experiments of another clone)

The figures: the learning curves of the three fine-tuning arms against agent steps, with the
threshold of steps_to_threshold (the paper's final figures), the evaluation reward during
correspondence learning of the default run and of each experiment, and the source agent's
learning curve; the stage adds the GIF of the transferred agent (ktrl.movie).
"""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import dvc.api
import yaml

from ktrl.config import TargetConfig
from ktrl.errors import KtError
from ktrl.formats.registry import game_format
from ktrl.io import atomic_path, write_json
from ktrl.sweeps import SWEEPS
from ktrl.sweeps import table as sweep_table
from ktrl.tables import cell, markdown

METRICS = Path("metrics")
EXPERIMENTS = METRICS / "experiments"
FIGURES = METRICS / "figures" / "report"  # the stage's output
EXPERIMENT_FIGURES = METRICS / "figures" / "experiments"  # written by collect, committed with git
RESULTS, ABLATION = METRICS / "results.md", METRICS / "ablation.md"
README = Path("README.md")
START, END = "<!-- results:start -->", "<!-- results:end -->"
PARAM_KEYS = ("env.game", "lambda_cyc", "lambda_q", "lambda_m", "target.transform",
              "correspondence.generator", "correspondence.steps")
METRIC_FILES = ("metrics/correspondence.json", "metrics/evaluate.json", "metrics/finetune.json")
STRIPS = "metrics/figures/correspondence_strips"
G_TARGET = "models/g_target.pt"
Q_SOURCE = "models/q_source.pt"
ARMS = (("transfer", "Q_S∘C, C fixed (transfer)", "tab:green"),
        ("naive", "Q_S without C (naive fine-tune)", "tab:orange"), ("scratch", "from scratch", "tab:gray"))

# The rows of README.md's table beside the default run: the paper's experiments and the vector-state
# one (metrics/results.md has every experiment and every sweep).
HEADLINE = ("cartpole", "exp1", "exp1-fw-800", "exp2-gan", "exp2-cyclegan", "exp2-resnet", "exp2-rr-fw",
            "affine-rot90", "affint-rot90-invert-joint")

PAPER_GENERATORS = ("rotation", "resnet", "resnet_rotation", None)  # None: an older snapshot
# The paper's figures, read off by DESIGN.md: best reward of Q_S(G_T(s)) on the target.
PAPER = {
    ("identity", "all lambdas 1"): "about +19 within about 8k steps",
    ("identity", "CycleGAN"): "about +19, then collapses",
    ("identity", "GAN"): "-21 to -18",
    ("rot90", "lambda_m 10"): "about +20 at about 39k steps",
    ("rot90", "GAN"): "-21",
    ("rot90", "CycleGAN"): "-21",
    ("rot90", "ResNet, lambda_m 10"): "peaks near -15.6",
    ("rot90", "ResNet, lambda_m 1, lambda_cyc 1"): "peaks near -15.6",
}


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


def finetune_is_its_own(root: Path, rev: str) -> bool:
    """Whether the fine-tuning metrics at `rev` were made from that commit's G_T (an experiment
    run up to `evaluate` carries its baseline's)."""
    return made_from_its_own(root, rev, "learn_correspondence", G_TARGET, "finetune_transfer")


def source_ran(root: Path, rev: str) -> bool:
    """Whether the experiment at `rev` learnt its own Q_S (its commit's train_source output differs
    from its baseline's, the commit's parent)."""
    made = _lock_md5(root, rev, "train_source", "outs", Q_SOURCE)
    return made is not None and made != _lock_md5(root, f"{rev}^", "train_source", "outs", Q_SOURCE)


def collect_experiments(root: Path = Path("."), rev: str | None = None, out: Path | None = None,
                        names: set[str] | None = None) -> list[str]:
    """Write metrics/experiments/<name>.json under `out` (default: `root`) for every named
    experiment of `root`'s current commit (or of `rev`, for experiments based on an earlier
    commit; only those in `names`, when given): the params of PARAM_KEYS and every other one that
    the experiment changed from its baseline, all its params (`full_params`), the commit it ran on
    (`main_rev`) and its metrics."""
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
                if not name or (names is not None and name not in names):
                    continue
                params = _params_of(data)
                changed = {k: v for k, v in params.items() if k not in PARAM_KEYS and baseline.get(k) != v}
                shown = data.get("metrics") or {}
                metrics = {f: _git_json(root, rev["rev"], f) or shown.get(f, {}).get("data")
                           for f in METRIC_FILES}
                if not finetune_is_its_own(root, rev["rev"]):
                    metrics["metrics/finetune.json"] = None
                ran = source_ran(root, rev["rev"])
                # A new Q_S that the correspondence did not use: its metrics are the baseline's.
                own_corr = not ran or made_from_its_own(root, rev["rev"], "train_source", Q_SOURCE,
                                                        "learn_correspondence")
                if not own_corr:
                    for f in METRIC_FILES:
                        metrics[f] = None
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
                    png = (subprocess.run(["git", "show", f"{rev['rev']}:{STRIPS}/step_{best:06d}.png"],
                                          cwd=root, capture_output=True).stdout
                           or _dvc_read(root, rev["rev"], f"{STRIPS}/step_{best:06d}.png"))
                    if png:
                        with atomic_path(out / EXPERIMENT_FIGURES / f"{name}_best_g_t.png") as tmp:
                            tmp.write_bytes(png)
                collected.append(name)
    return collected


def is_vector(params: dict[str, Any]) -> bool:
    """Whether a run's game has vector states, as the registry says (pong where none is named)."""
    try:
        return game_format(str(params.get("env.game") or "pong")).name == "vectors"
    except KtError:  # a game of no format here: not a vector-state run this report can draw
        return False


def _label(params: dict[str, Any]) -> str:
    lc, lq, lm = (float(params.get(k) or 0) for k in ("lambda_cyc", "lambda_q", "lambda_m"))
    gen = params.get("correspondence.generator")
    if lc == lq == lm == 0:
        kind = "GAN"
    elif lq == lm == 0:
        kind = "CycleGAN"
    elif lc == lq == lm == 1:
        kind = "all lambdas 1"
    else:
        kind = (f"lambda_m {lm:g}" + (f", lambda_q {lq:g}" if lq else "")
                + (f", lambda_cyc {lc:g}" if lc else ""))
    resnet = gen in ("resnet", "resnet_rotation") and params.get("target.transform") != "identity"
    return ("ResNet, " + kind) if resnet else kind


def load_rows() -> list[dict[str, Any]]:
    """The default run (from metrics/ and params.yaml) and every collected experiment."""
    import yaml

    rows = []
    params = _flat(yaml.safe_load(Path("params.yaml").read_text()))
    corr, ev = (json.loads(p.read_text()) if p.is_file() else None
                for p in (METRICS / "correspondence.json", METRICS / "evaluate.json"))
    source = METRICS / "source.json"
    if corr:
        rows.append({"name": "default (dvc repro)", "params": {k: params.get(k) for k in PARAM_KEYS},
                     "source": json.loads(source.read_text()) if source.is_file() else None,
                     "source_ran": source.is_file(),
                     "source_curve": read_csv(METRICS / "plots/source_curve.csv"),
                     "correspondence": corr, "evaluate": ev,
                     "eval_curve": read_csv(METRICS / "plots/correspondence_eval.csv")})
    for path in sorted(EXPERIMENTS.glob("*.json")):
        rows.append(json.loads(path.read_text()))
    return rows


def results_table(rows: list[dict[str, Any]]) -> str:
    header = ["run", "task", "target", "generator", "lambdas (cyc, q, m)", "best eval reward", "at step",
              "angle", "transfer reward (30 games) ± 95% CI", "transfer ratio", "wall s", "paper"]
    cells = []
    for r in rows:
        p, c, e = r["params"], r.get("correspondence") or {}, r.get("evaluate") or {}
        label = _label(p)
        transfer = (f"{cell(e.get('transfer_mean_reward'))} ± {cell(e.get('transfer_ci95'))}"
                    if e else "–")
        paper = ("– (the paper shows Atari only)" if is_vector(p)
                 else "– (not in the paper)" if p.get("correspondence.generator") not in PAPER_GENERATORS
                 else PAPER.get((str(p.get("target.transform")), label), "–"))
        cells.append([
            r["name"], str(p.get("env.game") or "pong"), str(p.get("target.transform")),
            str(p.get("correspondence.generator")),
            f"{cell(p.get('lambda_cyc'), 0)}, {cell(p.get('lambda_q'), 0)}, {cell(p.get('lambda_m'), 0)}",
            cell(c.get("best_eval_reward")), cell(c.get("best_step")), cell(c.get("angle_degrees")),
            transfer, cell(e.get("transfer_ratio"), 2), cell(c.get("wall_seconds"), 0), paper])
    return "\n".join(markdown(header, cells))


def source_table(rows: list[dict[str, Any]]) -> str:
    """Every run that learnt its own Q_S: the params it changed, its agent steps, whether it
    stopped early, its time, where the time went, and its 20-game evaluation."""
    header = ["run", "params changed", "agent steps", "stopped early", "train s", "agent steps/s",
              "env / act / learn s", "eval (20 games) ± std"]
    cells = []
    for r in rows:
        m = r.get("source") or {}
        if not r.get("source_ran") or not m:
            continue
        changed = ", ".join(f"{k}={v}" for k, v in sorted(r["params"].items())
                            if k not in PARAM_KEYS and v is not None) or "–"
        phases = (" / ".join(cell(m.get(f"{k}_seconds"), 0) for k in ("env", "act", "learn"))
                  if "env_seconds" in m else "–")
        cells.append([r["name"], changed, cell(m.get("env_steps")), cell(m.get("stopped_early", False)),
                      cell(m.get("train_seconds"), 0), cell(m.get("steps_per_second"), 0), phases,
                      f"{cell(m.get('eval_mean_reward'))} ± {cell(m.get('eval_std_reward'))}"])
    return "\n".join(markdown(header, cells))


def _option(key: str, value: Any) -> str:
    short = key.removeprefix("correspondence.")
    return f"{short}={value}" if not isinstance(value, bool) else (short if value else f"no {short}")


def ablation_table(rows: list[dict[str, Any]]) -> str:
    """The frame-task experiments as an ablation: each row a named experiment, every param it sets
    beyond the table's own columns, its updates, wall time, best eval and 30-game transfer."""
    header = ["experiment", "target", "generator", "lambdas (cyc, q, m)", "other params", "updates",
              "wall s", "best eval (5 games) at step", "transfer (30 games) ± 95% CI"]
    cells = []
    for r in rows:
        p, c, e = r["params"], r.get("correspondence") or {}, r.get("evaluate") or {}
        if is_vector(p) or r["name"].startswith("default"):
            continue
        others = ", ".join(_option(k, v) for k, v in sorted(p.items())
                           if k not in PARAM_KEYS and v is not None)
        transfer = (f"{cell(e.get('transfer_mean_reward'))} ± {cell(e.get('transfer_ci95'))}"
                    if e else "–")
        best = (f"{cell(c.get('best_eval_reward'))} at {cell(c.get('best_step'))}"
                if c.get("best_eval_reward") is not None else "–")
        cells.append([
            r["name"], str(p.get("target.transform")), str(p.get("correspondence.generator")),
            f"{cell(p.get('lambda_cyc'), 0)}, {cell(p.get('lambda_q'), 0)}, {cell(p.get('lambda_m'), 0)}",
            others or "–", cell(c["steps"] if c.get("steps") is not None else p.get("correspondence.steps")),
            cell(c.get("wall_seconds"), 0), best, transfer])
    return "\n".join(markdown(header, cells))


def finetune_table(f: dict[str, Any] | None = None, task: str = "rotated Pong") -> str:
    """The fine-tuning comparison: of the default run (metrics/finetune.json), or `f`."""
    if f is None:
        path = METRICS / "finetune.json"
        if not path.is_file():
            return ""
        f = json.loads(path.read_text())
    cells = []
    for arm, name in (("transfer", "Q_S∘C, C fixed (transfer)"), ("naive", "Q_S without C (naive)"),
                      ("scratch", "from scratch")):
        steps, played = f.get(f"steps_to_threshold_{arm}"), f.get(f"last_step_{arm}")
        cells.append([name, cell(f.get(f"first_window_reward_{arm}")),
                      cell(f.get(f"final_window_reward_{arm}")),
                      f"{steps:,}" if steps is not None else "not reached",
                      f"{played:,}" if played is not None else "–"])
    lines = [f"Fine-tuning on {task}, at most {f['budget_steps']:,} agent steps per arm, threshold "
             f"{f['threshold']:g} (mean of the last {f['window_games']} games):", "",
             *markdown(["arm", "first 20 games", "last 20 games", "steps to threshold", "curve ends at"],
                       cells)]
    red = f.get("training_time_reduction")
    lines += ["", f"training_time_reduction = 1 - transfer / scratch = **{cell(red, 3)}**"
              + (" (scratch censored at the budget: a lower bound)" if f.get("scratch_censored") else "")]
    return "\n".join(lines)


def _save(fig, name: str) -> Path:
    path = FIGURES / name
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png")
    return path


def _finetune_figure(plt, arms: dict[str, list[dict[str, float]]], ylim: tuple[float, float], title: str,
                     name: str, summary: dict[str, Any] | None = None) -> Path:
    """The three fine-tuning arms against agent steps, the metric's axis: with `summary` (the
    finetune.json), the threshold as a dashed line and each arm's first step at it as a dot."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for arm, label, color in ARMS:
        pts = arms.get(arm) or []
        ax.plot([p["step"] for p in pts], [p["reward"] for p in pts], label=label, color=color)
        reached = (summary or {}).get(f"steps_to_threshold_{arm}")
        if reached is not None:
            ax.plot([reached], [summary["threshold"]], "o", color=color, markersize=6)
    if summary and "threshold" in summary:
        ax.axhline(summary["threshold"], color="black", linestyle="--", linewidth=1,
                   label=f"threshold {summary['threshold']:g} (dots: first step at it)")
    window = (summary or {}).get("window_games", 20)
    ax.set(xlabel="agent steps", ylabel=f"mean score of the last {window} games", ylim=ylim, title=title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    path = _save(fig, name)
    plt.close(fig)
    return path


def render_figures(rows: list[dict[str, Any]]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    arms = {arm: read_csv(METRICS / f"plots/finetune_{arm}.csv") for arm, _, _ in ARMS}
    if any(arms.values()):
        summary_path = METRICS / "finetune.json"
        summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
        out.append(_finetune_figure(plt, arms, (-21.5, 21.5), "Learning rotated Pong", "finetune_curves.png",
                                    summary))
    frame_rows = [r for r in rows if not is_vector(r["params"])]
    vector_rows = [r for r in rows if is_vector(r["params"])]
    for r in vector_rows:
        curves = {arm: [{k: float(v) for k, v in p.items()} for p in pts]
                  for arm, pts in (r.get("finetune_curves") or {}).items()}
        if any(curves.values()):
            out.append(_finetune_figure(plt, curves, (0, 520), f"{r['name']}: learning "
                                        f"{r['params'].get('env.game')} through a "
                                        f"{r['params'].get('target.transform')}",
                                        f"{r['name']}_finetune_curves.png", r.get("finetune")))
        pts = [{k: float(v) for k, v in p.items()} for p in r.get("eval_curve") or []]
        if pts:
            fig, ax = plt.subplots(figsize=(7, 3.5))
            ax.plot([p["step"] for p in pts], [p["eval_reward"] for p in pts], marker="o", color="tab:green")
            ax.set(xlabel="correspondence updates", ylabel="mean return of Q_S(G_T(s))",
                   ylim=(0, 520), title=f"{r['name']}: {r['params'].get('env.game')} through a "
                                        f"{r['params'].get('target.transform')} of its state, "
                                        f"{r['params'].get('correspondence.generator')} G_T")
            ax.grid(alpha=0.3)
            out.append(_save(fig, f"{r['name']}_correspondence_eval.png"))
            plt.close(fig)
    if frame_rows:
        fig, ax = plt.subplots(figsize=(7, 4))
        for r in frame_rows:
            pts = [{k: float(v) for k, v in p.items()} for p in r.get("eval_curve") or []]
            if pts:
                ax.plot([p["step"] for p in pts], [p["eval_reward"] for p in pts], marker="o",
                        label=f"{r['name']}: {r['params'].get('target.transform')}, {_label(r['params'])}")
        ax.set(xlabel="correspondence updates", ylabel="mean score of Q_S(G_T(s)), 5 games",
               ylim=(-21.5, 21.5), title="Playing the target task through the learned correspondence")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        out.append(_save(fig, "correspondence_eval.png"))
        plt.close(fig)
    out += structured_figures(plt, frame_rows)
    source = read_csv(METRICS / "plots/source_curve.csv")
    if source:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot([p["step"] / 1e6 for p in source], [p["reward"] for p in source], color="tab:blue")
        ax.set(xlabel="agent steps (millions)", ylabel="mean score of the last 20 games",
               ylim=(-21.5, 21.5), title="train_source: Q_S learning Pong")
        ax.grid(alpha=0.3)
        out.append(_save(fig, "source_curve.png"))
        plt.close(fig)
    return out


def source_runs_figure(rows: list[dict[str, Any]]) -> list[Path]:
    """The learning curves of every run that learnt its own Q_S, in one figure (none if fewer
    than two such runs)."""
    runs = [r for r in rows if r.get("source_ran") and r.get("source_curve")]
    if len(runs) < 2:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for r in runs:
        pts = [{k: float(v) for k, v in p.items()} for p in r["source_curve"]]
        m = r.get("source") or {}
        label = f"{r['name']}: eval {cell(m.get('eval_mean_reward'))}, {cell(m.get('train_seconds'), 0)} s"
        ax.plot([p["step"] / 1e6 for p in pts], [p["reward"] for p in pts], label=label)
    ax.set(xlabel="agent steps (millions)", ylabel="mean score of the last 20 games", ylim=(-21.5, 21.5),
           title="train_source: every run that learnt its own Q_S")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    path = _save(fig, "source_runs.png")
    plt.close(fig)
    return [path]


def structured_figures(plt, rows: list[dict[str, Any]]) -> list[Path]:
    """<name>_structured.png for each row whose G_T has structured layers (an affine matrix, a
    grey-level map): learned beside what undoes the target exactly. The target's parameters are
    the row's, else params.yaml's (an experiment records only the params it changed)."""
    base = {"transform": "identity", "map_seed": 0, "zoom": 1.0, "shift": (0, 0), "gamma": 1.0,
            **(yaml.safe_load(Path("params.yaml").read_text()).get("target") or {})}
    out = []
    for r in rows:
        p = r["params"]
        values = {**base, **{k.split(".", 1)[1]: v for k, v in p.items() if k.startswith("target.")}}
        target = TargetConfig(**{**values, "shift": tuple(values["shift"])})
        fmt = game_format(str(p.get("env.game") or "pong"))
        fig = fmt.mapping_figure(plt, r.get("correspondence") or {}, target,
                                 f"{r['name']}: {p.get('correspondence.generator')} G_T on "
                                 f"{p.get('target.transform')} Pong")
        if fig is not None:
            out.append(_save(fig, f"{_file_name(r['name'])}_structured.png"))
            plt.close(fig)
    return out


def _file_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def write_readme_table(text: str, readme: Path = README) -> None:
    body = readme.read_text()
    if START not in body or END not in body:
        raise KtError(f"{readme}: no {START} ... {END} markers to write the results table between")
    head, rest = body.split(START, 1)
    _, tail = rest.split(END, 1)
    with atomic_path(readme) as tmp:
        tmp.write_text(f"{head}{START}\n{text}\n{END}{tail}")


def _tables(rows: list[dict[str, Any]]) -> str:
    """The results table of `rows`, then the fine-tuning tables of the default run and of each
    vector-state experiment that has its own."""
    table = results_table(rows) + "\n\n" + finetune_table()
    for r in rows:
        if is_vector(r["params"]) and r.get("finetune"):
            table += "\n\n" + finetune_table(r["finetune"], f"{r['params'].get('env.game')} through a "
                                                           f"{r['params'].get('target.transform')} "
                                                           f"(experiment {r['name']})")
    return table


def readme_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The default run and the HEADLINE experiments, in HEADLINE's order."""
    by_name = {r["name"]: r for r in rows}
    default = [r for r in rows if r["name"].startswith("default")]
    return default + [by_name[n] for n in HEADLINE if n in by_name]


def render() -> list[Path]:
    """The figures, metrics/results.md (every experiment, then every sweep) and metrics/ablation.md;
    the paths written."""
    rows = load_rows()
    corr_rows = [r for r in rows if r.get("correspondence")]  # not the runs of train_source alone
    paths = render_figures(corr_rows) + source_runs_figure(rows)
    table = _tables(corr_rows) + "\n\n" + source_table(rows)
    for path in sorted(SWEEPS.glob("*.json")):  # each sweep's points and summary (ktrl.sweep)
        table += "\n\n" + sweep_table(json.loads(path.read_text()))
    with atomic_path(RESULTS) as tmp:
        tmp.write_text(table + "\n")
    with atomic_path(ABLATION) as tmp:
        tmp.write_text(ablation_table(corr_rows) + "\n")
    return [*paths, RESULTS, ABLATION]


def write_readme(results: Path = RESULTS, readme: Path = README) -> Path:
    """The results table of the default run and the HEADLINE experiments into README.md, with a
    pointer to metrics/results.md (rendered first: `render`), which has them all."""
    if not results.is_file():
        raise KtError(f"{results}: not found (run `dvc repro report` or `python -m ktrl.report render`)")
    rows = [r for r in load_rows() if r.get("correspondence")]
    others = len(rows) - len(readme_rows(rows))
    text = _tables(readme_rows(rows))
    if others or list(SWEEPS.glob("*.json")):
        text += (f"\n\nEvery experiment ({others} more) and every sweep's table: "
                 f"[{results.as_posix()}]({results.as_posix()}).")
    write_readme_table(text, readme)
    return readme


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", nargs="?", choices=["all", "render", "readme", "collect"], default="all")
    parser.add_argument("--rev", help="collect: the experiments based on this commit (default HEAD)")
    parser.add_argument("--repo", type=Path, default=Path("."),
                        help="collect: the clone whose experiments to collect (written here)")
    args = parser.parse_args(argv)
    try:
        if args.command == "collect":
            names = collect_experiments(args.repo, rev=args.rev, out=Path("."))
            print(f"collected {len(names)} experiments: {', '.join(names)}")
            return
        paths = render() if args.command in ("all", "render") else []
        if args.command in ("all", "readme"):
            paths.append(write_readme())
        print("\n".join(str(p) for p in paths))
    except KtError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()
