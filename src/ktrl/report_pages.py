"""The blocks of README.md and the docs pages that the committed metrics make: each page holds a
block between `<!-- NAME:start -->` and `<!-- NAME:end -->`; `python -m ktrl.report pages` writes
them, and tests/test_report.py checks that every page holds what its metrics give.

A metric that is a DVC output (metrics/evaluate.json) is read as dvc.lock records it: from the
workspace, the local cache, or the bundled remote of a fresh clone.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import dvc.api

from ktrl.errors import KtError
from ktrl.evaluation import POLICIES, zero_shot_table
from ktrl.io import atomic_path
from ktrl.report_collect import METRICS, default_params, game_of, load_rows
from ktrl.report_records import (
    benchmark_block,
    breakout_rows,
    cartpole_block,
    diagnosis_block,
    finetune_full_budget_block,
    stage_times_block,
    variant_checks_block,
    variant_finetune_block,
    variants_block,
)
from ktrl.report_tables import (
    LAMBDAS,
    ablation_seeds_table,
    finetune_table,
    grid_table,
    named_runs_table,
    recipe_ablation_table,
    run_param,
    seed_runs,
    seeds_table,
    source_seeds_table,
    source_table,
    transfer_score,
)
from ktrl.sweeps import interval
from ktrl.tables import markdown

README = Path("README.md")


def markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:start -->", f"<!-- {name}:end -->"


def _split(page: Path, name: str) -> tuple[str, str, str]:
    """The page before the block `name`, the block, and the page after it (a one-line error where
    the page has no markers of `name`)."""
    start, end = markers(name)
    body = page.read_text()
    if start not in body or end not in body:
        raise KtError(f"{page}: no {start} ... {end} markers to write the {name} block between")
    head, rest = body.split(start, 1)
    block, tail = rest.split(end, 1)
    return head, block.strip("\n"), tail


def read_block(page: Path, name: str) -> str:
    """The text between a page's markers of `name`."""
    return _split(page, name)[1]


def write_block(page: Path, name: str, text: str) -> None:
    """`text` in place of the block `name` of `page`, the rest of the page as it was."""
    head, _, tail = _split(page, name)
    start, end = markers(name)
    with atomic_path(page) as tmp:
        tmp.write_text(f"{head}{start}\n{text}\n{end}{tail}")


def _committed_json(path: str) -> dict:
    try:
        return json.loads(dvc.api.read(path, repo="."))
    except Exception as e:  # not in the workspace, the cache or the remote: nothing to render from
        raise KtError(f"{path}: cannot be read as dvc.lock records it ({type(e).__name__})") from None


def evaluate_block() -> str:
    """The committed run's `evaluate`: every policy's mean ± 95% interval, and the ratio."""
    e = _committed_json("metrics/evaluate.json")
    p = default_params()
    target = f"{p.get('env.game')} through {p.get('target.transform')}"
    words = {"transfer": f"**transferred, Q_S(G_T(s)) on {target}**", "random": f"random, on {target}",
             "no_correspondence": f"Q_S on {target}, no correspondence",
             "source": f"Q_S on {p.get('env.game')} (the ceiling)"}
    rows = []
    for name in POLICIES:
        score = f"{e[f'{name}_mean_reward']:.2f} ± {e[f'{name}_ci95']:.2f}"
        rows.append([words[name], f"**{score}**" if name == "transfer" else score])
    rows.append(["`transfer_ratio`", f"**{e['transfer_ratio']:.2f}**"])
    intro = (f"[`metrics/evaluate.json`](../metrics/evaluate.json): {e['games']} games each from test seed "
             f"{e['test_seed']:,} (games that trained, stopped and selected nothing).\n\n")
    return intro + "\n".join(markdown(["policy", "mean score ± 95% CI"], rows))


def correspondence_block() -> str:
    """The committed run's `learn_correspondence`: the kept G_T, its angle, how exact, the time."""
    c, p = _committed_json("metrics/correspondence.json"), default_params()
    fraction = p.get("correspondence.stop_fraction")
    stop = (f", where learning stopped (`stop_fraction` {fraction:g} of Q_S's score)"
            if c["stopped_early"] else f" of {c['steps']} updates")
    rows = [[f"`best_eval_reward` ({p.get('correspondence.eval_games')} selection games)",
             f"**{c['best_eval_reward']:g}** at update {c['best_step']}{stop}"],
            ["`angle_degrees` of the kept G_T",
             f"{c['angle_degrees']:g} (the search over {c['angle_search_candidates']} start angles)"],
            ["`true_inverse_exact_fraction`", f"{100 * c['true_inverse_exact_fraction']:.0f}% of the pixels "
             "of the unrotated frames given back exactly"],
            ["`wall_seconds`", f"**{c['wall_seconds']:.0f} s** of learning"]]
    return "\n".join(markdown(["metric ([`metrics/correspondence.json`](../metrics/correspondence.json))",
                               "value"], rows))


def source_block() -> str:
    """The committed run's `train_source`: its score, steps, time and where the time went."""
    m = _committed_json("metrics/source.json")
    stops = m.get("stop_evaluations") or []
    stopped = (f" (stopped early: the stop evaluation at {stops[-1]['step']:,} scored {stops[-1]['score']:g} "
               f"over {stops[-1]['games']} games)" if m.get("stopped_early") and stops else " (the budget)")
    rows = [[f"`eval_mean_reward` ({m['eval_games']} games from test seed {m['test_seed']:,})",
             f"**{m['eval_mean_reward']:g}** (std {m['eval_std_reward']:g})"],
            ["`env_steps`", f"{m['env_steps']:,}{stopped}"],
            ["`train_seconds` / `wall_seconds`", f"{m['train_seconds']:,.0f} / {m['wall_seconds']:,.0f} s "
             f"({m['wall_seconds'] / 60:.1f} min)"],
            ["`steps_per_second` (agent steps while learning)", f"{m['steps_per_second']:,.0f}"],
            ["`env_seconds` / `act_seconds` / `learn_seconds`",
             " / ".join(f"{m[f'{k}_seconds']:,.0f}" for k in ("env", "act", "learn")) + " s"]]
    return "\n".join(markdown(["metric ([`metrics/source.json`](../metrics/source.json))", "value"], rows))


SOURCE_SEEDS = ("default (dvc repro)", "src-seed1-ranges", "src-seed2-ranges")
# The frame-wise ResNet recipe with M_S from Q_S's own play (ktrl.presets), judged at seeds no choice
# looked at: the -simple presets at 3, 4 and 5, exp1-fw-long at 6, 7 and 8, exp1-fw-starts at 9, 10
# and 11, exp1-fw-starts-eps at 12 to 16.
SIMPLE_RECIPES = ("exp1-fw-simple", "exp2-rr-fw-simple", "exp1-fw-long", "exp1-fw-starts",
                  "exp1-fw-starts-eps")


def _source_seed_runs() -> list[dict]:
    """Q_S at the defaults at each seed that ran: the committed run (metrics/source.json as
    dvc.lock records it, at params.yaml's seed), then the named experiments of SOURCE_SEEDS."""
    committed = {"name": SOURCE_SEEDS[0], "full_params": default_params(),
                 "source": _committed_json("metrics/source.json")}
    runs = {r["name"]: r for r in load_rows()} | {committed["name"]: committed}
    return [runs[n] for n in SOURCE_SEEDS if (runs.get(n) or {}).get("source")]


def source_seeds_block() -> str:
    """Q_S at the defaults at seeds 0 (the committed run), 1 and 2, from their metrics."""
    runs = _source_seed_runs()
    return source_seeds_table(runs, tuple(r["name"] for r in runs))


def source_history_block() -> str:
    """The source runs made before the game-seed ranges (their metrics have no `test_seed`)."""
    return source_table([r for r in load_rows() if r["name"].startswith(("src-", "pipeline-seeds-"))
                         and "test_seed" not in (r.get("source") or {})])


def memories_block() -> str:
    """The committed run's M_S and M_T: transitions, size on disk, the policy that played."""
    m = {side: _committed_json(f"metrics/{side}_memory.json") for side in ("source", "target")}
    rows = [["transitions", *(f"{m[k][f'{k}_transitions']:,}" for k in m)],
            ["size on disk", *(f"{m[k][f'{k}_bytes'] / 1e6:.1f} MB" for k in m)],
            ["policy (epsilon)", *(f"`{m[k][f'{k}_policy']}` ({m[k][f'{k}_epsilon']:g})" for k in m)],
            ["games that ended", *(str(m[k][f"{k}_games_ended"]) for k in m)]]
    header = ["metric", "M_S ([`metrics/source_memory.json`](../metrics/source_memory.json))",
              "M_T ([`metrics/target_memory.json`](../metrics/target_memory.json))"]
    return "\n".join(markdown(header, rows))


def stage_results_block() -> str:
    """One line per stage of the committed run, from its metrics as dvc.lock records them."""
    s, e = _committed_json("metrics/source.json"), _committed_json("metrics/evaluate.json")
    f_s, c = _committed_json("metrics/env_model.json"), _committed_json("metrics/correspondence.json")
    f, m = _committed_json("metrics/finetune.json"), _committed_json("metrics/source_memory.json")
    t = _committed_json("metrics/target_memory.json")
    rows = [["train_source", f"Q_S {s['eval_mean_reward']:g} over {s['eval_games']} test games after "
                             f"{s['env_steps']:,} agent steps ([source agent](source-agent.md))"],
            ["collect_source_memory, collect_target_memory",
             f"M_S and M_T of {m['source_transitions']:,} and {t['target_transitions']:,} transitions "
             "([memories](memories.md))"],
            ["train_env_model", f"held-out L1 {100 * f_s['improvement_over_copy']:.0f}% below the copy "
                                "baseline ([environment model](env-model.md))"],
            ["learn_correspondence", f"G_T kept at update {c['best_step']}, {c['best_eval_reward']:g} over "
                                     f"the selection games, {c['wall_seconds']:.0f} s "
                                     "([correspondence](correspondence.md))"],
            ["evaluate", f"transfer {transfer_score(e)} over {e['games']} test games, transfer_ratio "
                         f"{e['transfer_ratio']:.2f} ([evaluation](evaluation.md))"],
            ["finetune_*, compare_finetune", f"training_time_reduction {f['training_time_reduction']:.2f} "
                                             "([fine-tuning](finetuning.md))"]]
    return "\n".join(markdown(["stage", "committed result"], rows))


def breakout_source_block() -> str:
    """Every run that learnt a Breakout Q_S (`breakout`, `breakout-sched`, then the variant runs
    whose own train_source ran), from their snapshots."""
    rows = [r for r in load_rows() if game_of(r.get("full_params", {})) == "breakout" and r.get("source_ran")]
    own_runs = ("breakout", "breakout-sched")
    one_per_q_s: dict[str, dict] = {}  # runs that restored one Q_S from the run-cache share a row
    for r in sorted(rows, key=lambda r: (r["name"] not in own_runs, r["name"])):
        key = json.dumps(r["source"], sort_keys=True)
        shared = one_per_q_s.get(key)
        one_per_q_s[key] = {**shared, "name": f"{shared['name']}, {r['name']}"} if shared else r
    return source_table(list(one_per_q_s.values()))


def env_model_block() -> str:
    """The committed run's F_S: L1 of the predicted next frame on the held-out transitions."""
    m = _committed_json("metrics/env_model.json")
    rows = [["copy baseline (s_t+1 = s_t)", f"{m['copy_baseline_val_l1']:.5f}"],
            ["**F_S**", f"**{m['val_l1']:.5f}** ({100 * m['improvement_over_copy']:.0f}% below copy)"],
            ["F_S fed another action", f"{m['val_l1_other_action']:.5f}"],
            [f"F_S without the dead zone ({m['dead_zone']:g})", f"{m['val_l1_without_dead_zone']:.5f}"]]
    intro = (f"[`metrics/env_model.json`](../metrics/env_model.json): {len(m['history'])} epochs on "
             f"{m['train_transitions']:,} transitions; L1 on the {m['val_transitions']:,} held out:\n\n")
    return intro + "\n".join(markdown(["", "L1"], rows))


def finetune_block() -> str:
    """The committed run's fine-tuning arms (metrics/finetune.json)."""
    return finetune_table(_committed_json("metrics/finetune.json"))


def _per_seed(scores: list[float]) -> str:
    """A headline cell: the mean over seeds, its 95% interval, then each seed's score."""
    s = interval(scores)
    return (f"mean {s['mean']:.2f}, 95% interval [{s['ci95_low']:.2f}, {s['ci95_high']:.2f}]; "
            + ", ".join(f"{v:.2f}" for v in scores))


def headline_block() -> str:
    """README's headline numbers: the committed run, then the named experiments they summarise."""
    e, c = _committed_json("metrics/evaluate.json"), _committed_json("metrics/correspondence.json")
    f = _committed_json("metrics/finetune.json")
    loaded = load_rows()
    runs = {r["name"]: r for r in loaded}
    rows = [["the default, `dvc repro` (rotated Pong, `rotation`)",
             f"**{transfer_score(e)}**, ratio {e['transfer_ratio']:.2f}; "
             f"G_T kept at update {c['best_step']} after {c['wall_seconds']:.0f} s of learning",
             "[evaluation](docs/evaluation.md)"],
            ["fine-tuning through G_T against from scratch",
             f"`training_time_reduction` **{f['training_time_reduction']:.2f}**",
             "[fine-tuning](docs/finetuning.md)"],
            ["structured generators, " + ", ".join(f"`{n}`" for n in STRUCTURED_RUNS[:5]),
             ", ".join(transfer_score(runs[n]["evaluate"]) for n in STRUCTURED_RUNS[:5] if n in runs),
             "[structured](docs/structured.md#transfer-table)"]]
    for recipe in ("exp2-rr-fw", "exp1-fw", "exp1-fw-800", *SIMPLE_RECIPES):
        ran = [r for r in seed_runs(loaded, recipe) if r.get("evaluate")]
        if not ran:
            continue
        seeds = ", ".join(str(run_param(r, "correspondence.seed_offset")) for r in ran)
        anchor = ("the-simpler-recipe-at-seeds-no-choice-looked-at" if recipe in SIMPLE_RECIPES
                  else "on-the-seed-ranges-three-seeds-of-the-resnet-arm")
        score = (_per_seed([r["evaluate"]["transfer_mean_reward"] for r in ran]) if len(ran) > 1
                 else transfer_score(ran[0]["evaluate"]))
        at = f"correspondence seed{'s' * (len(ran) > 1)} {seeds}"
        rows.append([f"the frame-wise ResNet, `{recipe}`, at {at}", score,
                     f"[correspondence](docs/correspondence.md#{anchor})"])
    sources = _source_seed_runs()
    if len(sources) > 1:
        seeds = ", ".join(str(r["full_params"].get("seed")) for r in sources)
        rows.append([f"the source agent Q_S at the defaults, seeds {seeds} (20 test games each)",
                     _per_seed([r["source"]["eval_mean_reward"] for r in sources]),
                     "[source agent](docs/source-agent.md#the-defaults-at-seeds-0-1-and-2)"])
    rows += breakout_rows(runs)
    header = ["what (30 test games each, from seeds no other stage plays)", "score ± 95% CI", "more"]
    return "\n".join(markdown(header, rows))


def zero_shot_block(game: str) -> Callable[[], str]:
    def render() -> str:
        return zero_shot_table(json.loads((METRICS / "zero_shot" / f"{game}.json").read_text())["scores"])

    return render


def seeds_block() -> str:
    """The ResNet recipes at each correspondence seed, from their snapshots in metrics/experiments/."""
    return seeds_table(load_rows(), ("exp2-rr-fw", "exp1-fw", "exp1-fw-800"))


def sweep_block(name: str, key: str = "correspondence.seed_offset") -> Callable[[], str]:
    """A seeds sweep `name` from its points' snapshots (`NAME-seed_offsetN`, `NAME-seedN`), by the
    seed key it set."""
    def render() -> str:
        return seeds_table(load_rows(), (name,), key)

    return render


def grid_block() -> str:
    """The lambda grid's points from their snapshots, the params.yaml default marked."""
    p = default_params()
    return grid_table(load_rows(), "grid", tuple(float(p.get(k)) for k in LAMBDAS))


def simple_seeds_block() -> str:
    """The simpler frame-wise recipe at the correspondence seeds it ran, from their snapshots."""
    return seeds_table(load_rows(), SIMPLE_RECIPES)


def ablation_block() -> str:
    """exp1-fw and each of its ablation rows (`exp1-fw-no-PART`), from their snapshots."""
    return recipe_ablation_table(load_rows(), "exp1-fw")


def ablation_seeds_block() -> str:
    """exp1-fw and its ablation rows over the correspondence seeds they ran, from their snapshots."""
    return ablation_seeds_table(load_rows(), "exp1-fw")


STRUCTURED_RUNS = ("affine-shift", "affine-zoom", "affine-rot90", "affint-rot90-invert-joint",
                   "intensity-invert", "affine-shift-staged", "affine-zoom-staged")


def structured_block() -> str:
    """The structured generators' named runs, from their snapshots."""
    return named_runs_table(load_rows(), STRUCTURED_RUNS)


# The structured runs made before the game-seed ranges, with the searches of that time.
EARLIER_STRUCTURED_RUNS = ("affine-hflip", "affine-vflip", "affint-rot90-invert", "affine-rot90-drift",
                           "affine-transformzoom", "affine-transformshift")


def gan_baselines_block() -> str:
    """The paper's GAN and CycleGAN baselines on rotated Pong, from their snapshots."""
    return named_runs_table(load_rows(), ("exp2-gan", "exp2-cyclegan"))


EARLIER_RESNET_RUNS = ("exp1", "exp2-resnet", "exp1-6k", "exp1-fullres", "exp1-fullres-rand")


def earlier_resnet_block() -> str:
    """The ResNet runs before the frame-wise recipe, from their snapshots."""
    return named_runs_table(load_rows(), EARLIER_RESNET_RUNS)


def structured_earlier_block() -> str:
    """The structured runs before the game-seed ranges, from their snapshots."""
    return named_runs_table(load_rows(), EARLIER_STRUCTURED_RUNS)


# name -> (page, what renders it)
BLOCKS: dict[str, tuple[Path, Callable[[], str]]] = {
    "headline": (README, headline_block),
    "evaluate": (Path("docs/evaluation.md"), evaluate_block),
    "stage-times": (Path("docs/reproduce.md"), stage_times_block),
    "source-run": (Path("docs/source-agent.md"), source_block),
    "source-seeds": (Path("docs/source-agent.md"), source_seeds_block),
    "source-history": (Path("docs/source-agent.md"), source_history_block),
    "correspondence-run": (Path("docs/correspondence.md"), correspondence_block),
    "env-model-run": (Path("docs/env-model.md"), env_model_block),
    "memories-run": (Path("docs/memories.md"), memories_block),
    "stage-results": (Path("docs/report.md"), stage_results_block),
    "source-breakout": (Path("docs/source-agent.md"), breakout_source_block),
    "finetune-run": (Path("docs/finetuning.md"), finetune_block),
    "finetune-full-budget": (Path("docs/finetuning.md"), finetune_full_budget_block),
    "zero-shot-breakout": (Path("docs/targets.md"), zero_shot_block("breakout")),
    "zero-shot-breakout-undone": (Path("docs/targets.md"), zero_shot_block("breakout-undone")),
    "breakout-variants": (Path("docs/targets.md"), variants_block),
    "breakout-finetune": (Path("docs/targets.md"), variant_finetune_block),
    "variant-checks": (Path("docs/targets.md"), variant_checks_block),
    "benchmark": (Path("docs/benchmark.md"), benchmark_block),
    "seeds": (Path("docs/correspondence.md"), seeds_block),
    "structured": (Path("docs/structured.md"), structured_block),
    "structured-earlier": (Path("docs/structured.md"), structured_earlier_block),
    "stop-seeds": (Path("docs/sweeps.md"), sweep_block("stop-seeds")),
    "seeds-sweep": (Path("docs/sweeps.md"), sweep_block("seeds")),
    "seeds120-sweep": (Path("docs/sweeps.md"), sweep_block("seeds120")),
    "pipeline-seeds-sweep": (Path("docs/sweeps.md"), sweep_block("pipeline-seeds", "seed")),
    "grid": (Path("docs/sweeps.md"), grid_block),
    "gan-baselines": (Path("docs/correspondence.md"), gan_baselines_block),
    "earlier-resnet": (Path("docs/correspondence.md"), earlier_resnet_block),
    "ablation": (Path("docs/correspondence.md"), ablation_block),
    "ablation-seeds": (Path("docs/correspondence.md"), ablation_seeds_block),
    "simple-seeds": (Path("docs/correspondence.md"), simple_seeds_block),
    "cartpole-run": (Path("docs/vector-states.md"), cartpole_block),
    "diagnosis": (Path("docs/correspondence.md"), diagnosis_block),
}


def write_pages() -> list[Path]:
    """Every block of BLOCKS rendered into its page; the pages written."""
    for name, (page, render) in BLOCKS.items():
        write_block(page, name, render())
    return sorted({page for page, _ in BLOCKS.values()})
