"""The report's figures: the fine-tuning arms' learning curves, the correspondence's evaluation
reward, the source agents' learning curves and the structured generators' maps."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import yaml

from ktrl.config import TargetConfig
from ktrl.formats.registry import game_format
from ktrl.games import score_axis
from ktrl.io import atomic_path
from ktrl.report_collect import (
    ARMS,
    FIGURES,
    METRICS,
    default_game,
    default_params,
    game_of,
    of_default_game,
    read_csv,
)
from ktrl.report_tables import run_label
from ktrl.tables import cell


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


def _own_figures(plt, r: dict[str, Any]) -> list[Path]:
    """A run of another game than params.yaml's: its fine-tuning curves and its evaluation curve,
    each a figure of its own on its game's score axis."""
    out = []
    ylim = score_axis(game_of(r["params"]))
    curves = {arm: [{k: float(v) for k, v in p.items()} for p in pts]
              for arm, pts in (r.get("finetune_curves") or {}).items()}
    if any(curves.values()):
        out.append(_finetune_figure(plt, curves, ylim, f"{r['name']}: learning "
                                    f"{r['params'].get('env.game')} through a "
                                    f"{r['params'].get('target.transform')}",
                                    f"{r['name']}_finetune_curves.png", r.get("finetune")))
    pts = [{k: float(v) for k, v in p.items()} for p in r.get("eval_curve") or []]
    if pts:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot([p["step"] for p in pts], [p["eval_reward"] for p in pts], marker="o", color="tab:green")
        ax.set(xlabel="correspondence updates", ylabel="mean return of Q_S(G_T(s))",
               ylim=ylim, title=f"{r['name']}: {r['params'].get('env.game')} through a "
                                f"{r['params'].get('target.transform')} of its state, "
                                f"{r['params'].get('correspondence.generator')} G_T")
        ax.grid(alpha=0.3)
        out.append(_save(fig, f"{r['name']}_correspondence_eval.png"))
        plt.close(fig)
    return out


def render_figures(rows: list[dict[str, Any]]) -> list[Path]:
    """The default run's fine-tuning curves and one figure of the evaluation curves of every run
    of params.yaml's game; a run of another game its own of each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    own_range = score_axis(default_game())
    arms = {arm: read_csv(METRICS / f"plots/finetune_{arm}.csv") for arm, _, _ in ARMS}
    if any(arms.values()):
        summary_path = METRICS / "finetune.json"
        summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
        title = f"Learning {default_game()} through {default_params().get('target.transform')}"
        out.append(_finetune_figure(plt, arms, own_range, title, "finetune_curves.png", summary))
    own_rows = [r for r in rows if of_default_game(r["params"])]
    other_rows = [r for r in rows if not of_default_game(r["params"])]
    for r in other_rows:
        out += _own_figures(plt, r)
    if own_rows:
        fig, ax = plt.subplots(figsize=(7, 4))
        for r in own_rows:
            pts = [{k: float(v) for k, v in p.items()} for p in r.get("eval_curve") or []]
            if pts:
                ax.plot([p["step"] for p in pts], [p["eval_reward"] for p in pts], marker="o",
                        label=f"{r['name']}: {r['params'].get('target.transform')}, {run_label(r['params'])}")
        ax.set(xlabel="correspondence updates", ylabel="mean score of Q_S(G_T(s)), 5 games",
               ylim=own_range, title="Playing the target task through the learned correspondence")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        out.append(_save(fig, "correspondence_eval.png"))
        plt.close(fig)
    out += structured_figures(plt, own_rows)
    source = read_csv(METRICS / "plots/source_curve.csv")
    if source:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot([p["step"] / 1e6 for p in source], [p["reward"] for p in source], color="tab:blue")
        ax.set(xlabel="agent steps (millions)", ylabel="mean score of the last 20 games",
               ylim=own_range, title=f"train_source: Q_S learning {default_game()}")
        ax.grid(alpha=0.3)
        out.append(_save(fig, "source_curve.png"))
        plt.close(fig)
    return out


def source_runs_figure(rows: list[dict[str, Any]]) -> list[Path]:
    """The learning curves of every run that learnt its own Q_S: one figure per game,
    source_runs.png for params.yaml's, source_runs_<game>.png for another."""
    runs = [r for r in rows if r.get("source_ran") and r.get("source_curve")]
    if not runs:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    own, out = default_game(), []
    for game in sorted({game_of(r["params"]) for r in runs}, key=lambda g: (g != own, g)):
        fig, ax = plt.subplots(figsize=(7, 4))
        for r in (r for r in runs if game_of(r["params"]) == game):
            pts = [{k: float(v) for k, v in p.items()} for p in r["source_curve"]]
            m = r.get("source") or {}
            label = (f"{r['name']}: eval {cell(m.get('eval_mean_reward'))}, "
                     f"{cell(m.get('train_seconds'), 0)} s")
            ax.plot([p["step"] / 1e6 for p in pts], [p["reward"] for p in pts], label=label)
        ax.set(xlabel="agent steps (millions)", ylabel="mean score of the last 20 games",
               ylim=score_axis(game), title=f"train_source: every run that learnt its own Q_S of {game}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
        out.append(_save(fig, "source_runs.png" if game == own else f"source_runs_{_file_name(game)}.png"))
        plt.close(fig)
    return out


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
        fmt = game_format(game_of(p))
        fig = fmt.mapping_figure(plt, r.get("correspondence") or {}, target,
                                 f"{r['name']}: {p.get('correspondence.generator')} G_T on "
                                 f"{p.get('target.transform')} {game_of(p)}")
        if fig is not None:
            out.append(_save(fig, f"{_file_name(r['name'])}_structured.png"))
            plt.close(fig)
    return out


def _file_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
