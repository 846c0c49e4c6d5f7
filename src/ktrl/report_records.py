"""Blocks of the docs rendered from records kept as plain files beside the metrics, not as
DVC outputs: the committed `make repro`'s stage times, the benchmark and diagnosis records, the
outputs of a fine-tuning run that played every arm to its budget, and the snapshots of the
CartPole experiment and of Breakout's visual variants."""

from __future__ import annotations

import json

from ktrl.report_collect import ARMS, METRICS, game_of, load_rows, read_csv
from ktrl.report_tables import finetune_table, selection_cell, transfer_score
from ktrl.tables import cell, markdown


def stage_times_block() -> str:
    """metrics/repro_times.md: the committed `make repro`'s stage times, machine and ceiling."""
    return (METRICS / "repro_times.md").read_text().strip("\n")


def records_block(folder: str) -> str:
    """Every .txt record of metrics/FOLDER, linked and as its command printed it."""
    parts = [f"[`{path}`](../{path}):\n\n```\n{path.read_text().strip()}\n```"
             for path in sorted((METRICS / folder).glob("*.txt"))]
    return "\n\n".join(parts)


def variant_checks_block() -> str:
    """Every `python -m ktrl.g_t_check` record of metrics/variants/."""
    return records_block("variants")


def benchmark_block() -> str:
    """Every benchmark record of metrics/benchmark/ (`python -m ktrl.benchmark --out`), its command first."""
    return records_block("benchmark")


FULL_BUDGET = METRICS / "finetune-full-budget"


def stop_point(curve: list[dict[str, float]], threshold: float, games: int = 20) -> dict[str, float] | None:
    """The curve's first point at which the mean of the last `games` games has held `threshold`
    for `games` games in a row (the rule of `finetune.stop_after_games`, read from the curve's
    points: a point counts once its window is full); None where it never does."""
    start = None
    for point in curve:
        if point["games"] < games or point["reward"] < threshold:
            start = None
            continue
        start = start or point
        if point["games"] - start["games"] >= games:
            return point
    return None


def finetune_full_budget_block() -> str:
    """The fine-tuning outputs kept in metrics/finetune-full-budget/: every arm to its budget."""
    f = json.loads((FULL_BUDGET / "finetune.json").read_text())
    arms_of = [arm for arm, *_ in ARMS]
    arms = {a: json.loads((FULL_BUDGET / f"finetune_{a}.json").read_text()) for a in arms_of}
    curves = {a: read_csv(FULL_BUDGET / f"finetune_{a}.csv") for a in arms_of}
    table = finetune_table({**f, **{f"last_step_{a}": arms[a]["env_steps"] for a in arms_of}})
    rows = []
    for a in arms_of:
        low, stop = min(curves[a], key=lambda p: p["reward"]), stop_point(curves[a], f["threshold"])
        rows.append([a, f"{arms[a]['wall_seconds'] / 60:.1f}", f"{low['reward']:g} at {low['step']:,.0f}",
                     f"{max(p['reward'] for p in curves[a]):g}",
                     f"{stop['step']:,.0f} ({stop['seconds']:.0f} s)" if stop else "never"])
    header = ["arm", "wall min", "lowest point (step)", "highest point",
              f"stop_after_games {f['window_games']} would stop it at (its wall s)"]
    ahead = "yes" if f["transfer_ahead_of_scratch_at_every_point"] else "no"
    return "\n".join([table, "", *markdown(header, rows), "",
                      f"Transfer ahead of scratch at every point: {ahead}."])


def cartpole_block() -> str:
    """The vector-state experiment (`make cartpole`) from its snapshot, metrics/experiments/cartpole.json."""
    run = json.loads((METRICS / "experiments" / "cartpole.json").read_text())
    s, c, e, f = run["source"], run["correspondence"], run["evaluate"], run["finetune"]

    def steps(key: str) -> str:
        value = f.get(f"steps_to_threshold_{key}")
        return f"{value:,} steps" if value is not None else f"never within {f['budget_steps']:,}"

    return "\n".join([
        f"- Q_S: {s['eval_mean_reward']:.1f} over {s['eval_games']} games after {s['env_steps']:,} "
        f"agent steps in {s['train_seconds']:g} s ({s['steps_per_second']:,.0f} agent steps/s);",
        f"- G_T ({run['full_params']['correspondence.generator']}): {c['best_eval_reward']:.1f} at update "
        f"{c['best_step']}{', where learning stopped' if c['stopped_early'] else ''}, "
        f"{c['wall_seconds']:g} s;",
        f"- evaluate, {e['games']} games: transfer **{e['transfer_mean_reward']:.1f}**, source "
        f"{e['source_mean_reward']:.1f}, random {e['random_mean_reward']:.1f}, Q_S without G_T "
        f"{e['no_correspondence_mean_reward']:.1f}: transfer_ratio {e['transfer_ratio']:.2f};",
        f"- fine-tuning to {f['threshold']:g}: transfer {steps('transfer')}, scratch {steps('scratch')}, "
        f"naive {steps('naive')}: training_time_reduction {f['training_time_reduction']:.2f}.",
    ])


def diagnosis_block() -> str:
    """Every record of metrics/diagnosis/ (`python -m ktrl.diagnose`'s output)."""
    return records_block("diagnosis")


def variant_runs(rows: list[dict]) -> list[dict]:
    """The runs of Breakout's visual variants through G_T (`breakout-VARIANT...` presets of
    ktrl.presets) that reached `evaluate`, by name."""
    return sorted((r for r in rows if r["name"].startswith("breakout-") and r.get("evaluate")
                   and game_of(r.get("full_params", {})) == "breakout"), key=lambda r: r["name"])


def arm_score(e: dict, arm: str) -> str:
    """An `evaluate` arm's mean ± 95% interval."""
    return f"{cell(e[f'{arm}_mean_reward'])} ± {cell(e[f'{arm}_ci95'])}"


def variants_table(rows: list[dict]) -> str:
    """Each variant's run through G_T: the learner's updates, wall time and kept G_T, then
    evaluate's arms on the same 30 test games, and the transfer as a share of Q_S's own score."""
    cells = []
    for r in variant_runs(rows):
        e, c, name = r["evaluate"], r.get("correspondence") or {}, r["name"]
        share = e["transfer_mean_reward"] / e["source_mean_reward"] if e["source_mean_reward"] else None
        arms = [arm_score(e, k) for k in ("source", "random", "no_correspondence")]
        cells.append([f"`{name}`", str(r["full_params"]["target.transform"]), cell(c.get("steps")),
                      cell(c.get("wall_seconds"), 0), selection_cell(r), *arms, transfer_score(e, bold=True),
                      cell(share, 2)])
    header = ["experiment", "variant", "updates", "wall s", "selection score of the kept G_T",
              "Q_S on Breakout", "random", "Q_S on the variant, no G_T", "Q_S through G_T ± 95% CI",
              "through G_T / Q_S on Breakout"]
    return "\n".join(markdown(header, cells)) if cells else "(No variant has run yet.)"


def variants_block() -> str:
    """Breakout's visual variants through G_T, from their snapshots in metrics/experiments/."""
    return variants_table(load_rows())


def finetuned_variants(rows: list[dict]) -> list[dict]:
    """The Breakout runs that ran the fine-tuning arms on a variant, by name."""
    return sorted((r for r in rows if r.get("finetune") and game_of(r.get("full_params", {})) == "breakout"),
                  key=lambda r: r["name"])


def variant_finetune_tables(rows: list[dict]) -> str:
    """The fine-tuning arms on Breakout's visual variants, each run's table and its figure."""
    return "\n\n".join(
        finetune_table(r["finetune"], f"Breakout with {r['full_params']['target.transform']} (`{r['name']}`)")
        + f"\n\n![{r['name']}: the three arms](../metrics/figures/report/{r['name']}_finetune_curves.png)"
        for r in finetuned_variants(rows)) or "(No variant has been fine-tuned yet.)"


def variant_finetune_block() -> str:
    """The fine-tuning arms on Breakout's visual variants, from the snapshots that ran them."""
    return variant_finetune_tables(load_rows())


def breakout_rows(runs: dict[str, dict]) -> list[list[str]]:
    """README's Breakout rows: the newest Breakout Q_S on its own test games, then each variant's
    best run through G_T (docs/targets.md has them all), beside Q_S on it without G_T and Q_S on
    Breakout (30 test games)."""
    source = next((runs[n] for n in ("breakout-sched", "breakout") if n in runs), None)
    rows = []
    if source:
        b = source["source"]
        rows.append([f"Breakout, `{source['name']}`: Q_S on its own 20 test games",
                     f"{cell(b['eval_mean_reward'], 2)} (std {b['eval_std_reward']:.1f}) after "
                     f"{b['env_steps'] / 1e6:.1f}M steps in {b['train_seconds'] / 60:.0f} min",
                     "[source agent](docs/source-agent.md#breakout)"])
    best: dict[str, dict] = {}
    for r in variant_runs(list(runs.values())):  # by name: of equal scores, the first name is kept
        variant = r["full_params"]["target.transform"]
        if variant not in best or r["evaluate"]["transfer_mean_reward"] > best[variant]["evaluate"][
                "transfer_mean_reward"]:
            best[variant] = r
    for r in sorted(best.values(), key=lambda r: r["name"]):
        e, gated = r["evaluate"], r["full_params"].get("evaluate.still_gate", False)
        anchor = "behind-the-still-gate" if gated else "through-a-learned-g_t"
        rows.append([f"Breakout's `{r['full_params']['target.transform']}` variant, `{r['name']}`: Q_S "
                     f"through G_T{' behind the still gate' if gated else ''}; without G_T; on Breakout",
                     f"**{transfer_score(e)}**; {arm_score(e, 'no_correspondence')}; "
                     f"{arm_score(e, 'source')}", f"[targets](docs/targets.md#{anchor})"])
    for r in finetuned_variants(list(runs.values())):
        f, last = r["finetune"], (cell(r["finetune"].get(f"final_window_reward_{arm}")) for arm, _, _ in ARMS)
        rows.append([f"Breakout's `{r['full_params']['target.transform']}` variant, `{r['name']}`: the "
                     f"last 20 games of fine-tuning ({f['budget_steps']:,} agent steps at most) through G_T; "
                     "naive; from scratch", "; ".join(last),
                     "[targets](docs/targets.md#fine-tuning-on-a-variant)"])
    return rows
