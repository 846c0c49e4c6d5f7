"""The report's markdown tables: results, source runs, the ablation and fine-tuning."""

from __future__ import annotations

import json
import math
import re
from typing import Any

from ktrl.report_collect import METRICS, PARAM_KEYS, game_of, of_default_game
from ktrl.sweeps import interval
from ktrl.tables import cell, markdown

PAPER_GAME = "pong"  # every experiment of the paper plays Pong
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


def run_label(params: dict[str, Any]) -> str:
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


def results_table(rows: list[dict[str, Any]]) -> str:
    header = ["run", "task", "target", "generator", "lambdas (cyc, q, m)", "best eval reward", "at step",
              "angle", "transfer reward (30 games) ± 95% CI", "transfer ratio", "wall s", "paper"]
    cells = []
    for r in rows:
        p, c, e = r["params"], r.get("correspondence") or {}, r.get("evaluate") or {}
        label = run_label(p)
        transfer = (f"{cell(e.get('transfer_mean_reward'))} ± {cell(e.get('transfer_ci95'))}"
                    if e else "–")
        paper = ("– (the paper shows Pong only)" if game_of(p) != PAPER_GAME
                 else "– (not in the paper)" if p.get("correspondence.generator") not in PAPER_GENERATORS
                 else PAPER.get((str(p.get("target.transform")), label), "–"))
        cells.append([
            r["name"], game_of(p), str(p.get("target.transform")),
            str(p.get("correspondence.generator")),
            f"{cell(p.get('lambda_cyc'), 0)}, {cell(p.get('lambda_q'), 0)}, {cell(p.get('lambda_m'), 0)}",
            cell(c.get("best_eval_reward")), cell(c.get("best_step")), cell(c.get("angle_degrees")),
            transfer, cell(e.get("transfer_ratio"), 2), cell(c.get("wall_seconds"), 0), paper])
    return "\n".join(markdown(header, cells))


LAMBDAS = ("lambda_cyc", "lambda_q", "lambda_m")


def grid_table(rows: list[dict[str, Any]], sweep: str, default: tuple[float, ...] = ()) -> str:
    """A lambda grid's points (`SWEEP-lambda_cycA-lambda_qB-lambda_mC`), by their lambdas (the
    point at `default` marked): the kept G_T's selection score and angle, the last evaluation, the
    30-game transfer, the learner's wall time and the paper's figure for that point's kind of run."""
    point = re.compile(rf"{re.escape(sweep)}(-lambda_\w+?\d+(\.\d+)?)+")
    points = sorted((r for r in rows if point.fullmatch(r["name"])),
                    key=lambda r: tuple(float(r["params"].get(k) or 0) for k in LAMBDAS))
    cells = []
    for r in points:
        p, c, e = r["params"], r.get("correspondence") or {}, r.get("evaluate") or {}
        label, lambdas = run_label(p), tuple(float(p.get(k) or 0) for k in LAMBDAS)
        kinds = [label] * (label in ("GAN", "CycleGAN", "all lambdas 1"))
        kinds += ["the default"] * (lambdas == default)
        cells.append([", ".join(f"{v:g}" for v in lambdas) + (f" ({', '.join(kinds)})" if kinds else ""),
                      f"{cell(c.get('best_eval_reward'))} at {c.get('best_step')}",
                      cell(c.get("final_eval_reward")), cell(c.get("angle_degrees"), 2),
                      transfer_score(e) if e else "–", cell(c.get("wall_seconds"), 0),
                      PAPER.get((str(p.get("target.transform")), label), "")])
    header = ["lambda_cyc, lambda_q, lambda_m", "kept G_T: selection score at update",
              "last evaluation", "angle of the kept G_T", "30-game transfer ± 95% CI",
              "learn_correspondence wall s", "paper"]
    return "\n".join(markdown(header, cells))


def over_seeds(scores: list[float]) -> str:
    """The mean of `scores` (one per seed) with the 95% interval of that mean (Student's t over
    seeds), and their range."""
    s = interval(scores)
    return (f"mean **{s['mean']:.2f}**, 95% interval of the mean "
            f"[{s['ci95_low']:.2f}, {s['ci95_high']:.2f}], from {s['min']:.2f} to {s['max']:.2f}")


def _learning(curve: list[dict[str, str]]) -> tuple[str, str]:
    """The best learning mean of a source curve at its step, and the last one."""
    points = [(float(p["reward"]), int(p["step"])) for p in curve if not math.isnan(float(p["reward"]))]
    if not points:
        return "–", "–"
    best, at = max(points, key=lambda p: (p[0], -p[1]))
    return f"{best:g} at {at / 1e6:.2f}M", f"{points[-1][0]:g}"


SOURCE_KEYS = ("seed", "device", "env.", "source.")  # the params train_source reads


def source_table(rows: list[dict[str, Any]]) -> str:
    """Every run that learnt its own Q_S: the params of train_source it changed, its agent steps, whether it
    stopped early, its time, where the time went, its learning curve's best and last means (of
    the last 20 learning games, a point every `source.curve_every` steps) and its 20-game
    evaluation."""
    header = ["run", "params changed", "agent steps", "stopped early", "train s", "agent steps/s",
              "env / act / learn s", "best learning mean at", "last learning mean", "eval (20 games) ± std"]
    cells = []
    for r in rows:
        m = r.get("source") or {}
        if not r.get("source_ran") or not m:
            continue
        changed = ", ".join(f"{k}={v}" for k, v in sorted(r["params"].items())
                            if k not in PARAM_KEYS and v is not None and k.startswith(SOURCE_KEYS)) or "–"
        phases = (" / ".join(cell(m.get(f"{k}_seconds"), 0) for k in ("env", "act", "learn"))
                  if "env_seconds" in m else "–")
        stopped = "yes" if m.get("stopped_early") else "no"
        cells.append([r["name"], changed, f"{m.get('env_steps', 0):,}", stopped,
                      cell(m.get("train_seconds"), 0), cell(m.get("steps_per_second"), 0), phases,
                      *_learning(r.get("source_curve") or []),
                      f"**{cell(m.get('eval_mean_reward'), 2)}** ± {cell(m.get('eval_std_reward'), 2)}"])
    return "\n".join(markdown(header, cells))


def _stops(m: dict[str, Any]) -> str:
    """A run's stop evaluations: each one's score at its step, over how many games."""
    stops = m.get("stop_evaluations") or []
    return "; ".join(f"{s['score']:g} at {s['step'] / 1e6:.2f}M ({s['games']})" for s in stops) or "none"


def source_seeds_table(rows: list[dict[str, Any]], names: tuple[str, ...]) -> str:
    """The runs `names` (those collected) as Q_S at one seed each: its steps, stop evaluations,
    time and 20-game test score; then the mean over the seeds with a 95% interval of that mean."""
    by_name = {r["name"]: r for r in rows}
    runs = [by_name[n] for n in names if (by_name.get(n) or {}).get("source")]
    cells = [[f"`{r['name']}`", str(run_param(r, "seed")), f"{r['source']['env_steps']:,}",
              "yes" if r["source"].get("stopped_early") else "no", _stops(r["source"]),
              cell(r["source"]["train_seconds"] / 60, 1), cell(r["source"]["steps_per_second"], 0),
              f"{r['source']['test_seed']:,}",
              f"**{cell(r['source']['eval_mean_reward'], 2)}** ± {cell(r['source']['eval_std_reward'], 2)}"]
             for r in runs]
    header = ["run", "seed", "agent steps", "stopped", "stop evaluations: score at step (games)",
              "train min", "agent steps/s", "first test seed", "eval (20 games) ± std"]
    lines = markdown(header, cells)
    if len(runs) > 1:
        scores = [r["source"]["eval_mean_reward"] for r in runs]
        lines += ["", f"Over {len(runs)} seeds: {over_seeds(scores)}."]
    return "\n".join(lines)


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
        if not of_default_game(p) or r["name"].startswith("default"):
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
    if red is None:
        lines += ["", "training_time_reduction: none, the transfer arm did not reach the threshold"]
    else:
        lines += ["", f"training_time_reduction = 1 - transfer / scratch = **{cell(red, 3)}**"
                  + (" (scratch censored at the budget: a lower bound)" if f.get("scratch_censored") else "")]
    return "\n".join(lines)


def selection_cell(r: dict[str, Any]) -> str:
    """The kept G_T's selection score, over how many games (or one game per start), at which update."""
    c, p = r.get("correspondence") or {}, r.get("full_params", {})
    if c.get("best_eval_reward") is None:
        return "–"
    games = p.get("correspondence.eval_games")
    over = (f" ({p['env.noop_max'] - 1} starts)" if p.get("correspondence.eval_starts")
            else f" ({games} games)" if games else "")
    return f"{cell(c['best_eval_reward'])}{over} at {c.get('best_step')}"


def transfer_score(e: dict[str, Any], bold: bool = False) -> str:
    """An `evaluate` metrics' transfer: mean ± 95% interval, to 2 decimals."""
    mean = cell(e["transfer_mean_reward"], 2)
    return f"{f'**{mean}**' if bold else mean} ± {cell(e['transfer_ci95'], 2)}"


def _transfer(r: dict[str, Any]) -> tuple[str, str]:
    e = r.get("evaluate") or {}
    if not e:
        return "–", "–"
    return transfer_score(e, bold=True), cell(round(e["transfer_ratio"], 2) + 0.0, 2)  # + 0.0: no "-0.00"


def _run_cells(r: dict[str, Any]) -> list[str]:
    """updates, stopped, wall s, the kept G_T's selection score, test transfer, ratio."""
    c = r.get("correspondence") or {}
    return [cell(c.get("steps")), "yes" if c.get("stopped_early") else "no", cell(c.get("wall_seconds"), 0),
            selection_cell(r), *_transfer(r)]


RUN_HEADER = ["updates", "stopped", "wall s", "selection score of the kept G_T", "test transfer ± 95% CI",
              "ratio"]


def run_param(r: dict[str, Any], key: str) -> Any:
    """A run's value of `key`: from all its params, or (a snapshot made before they were kept)
    from those it changed; 0 where neither has it (every seed key defaults to 0)."""
    return (r.get("full_params") or r["params"]).get(key) or 0


def at_a_seed(name: str, recipe: str) -> bool:
    """Whether the run `name` is `recipe` at some seed: `NAME`, `NAME-seedN` (a named experiment)
    or `NAME-seed_offsetN` / `NAME-seedN` (a sweep's point)."""
    return re.fullmatch(rf"{re.escape(recipe)}(-seed(_offset)?\d+)?", name) is not None


def seed_runs(rows: list[dict[str, Any]], recipe: str, key: str = "correspondence.seed_offset"
              ) -> list[dict[str, Any]]:
    """The runs of `recipe` at each seed of `key`, by seed."""
    return sorted((r for r in rows if at_a_seed(r["name"], recipe)), key=lambda r: run_param(r, key))


def _evaluations(r: dict[str, Any]) -> str:
    """The learner's selection scores at its evaluations, in order."""
    return ", ".join(f"{float(p['eval_reward']):g}" for p in r.get("eval_curve") or []) or "–"


SEED_KEYS = {"correspondence.seed_offset": "correspondence seed", "seed": "seed"}


def seeds_table(rows: list[dict[str, Any]], recipes: tuple[str, ...],
                key: str = "correspondence.seed_offset") -> str:
    """Each recipe at every seed of `key` it ran (`NAME`, `NAME-seedN`): what the run gave, its
    selection scores and what G_T found; then the mean over its seeds with a 95% interval of that
    mean (Student's t over seeds)."""
    cells, summaries = [], []
    for recipe in recipes:
        runs = seed_runs(rows, recipe, key)
        cells += [[f"`{r['name']}`", str(run_param(r, key)), *_run_cells(r), _evaluations(r),
                   _found(r.get("correspondence") or {})] for r in runs]
        scores = [r["evaluate"]["transfer_mean_reward"] for r in runs if r.get("evaluate")]
        if len(scores) > 1:
            summaries.append(f"- `{recipe}` over {len(scores)} seeds: {over_seeds(scores)}")
    header = ["experiment", SEED_KEYS[key], *RUN_HEADER, "selection scores at each evaluation", "G_T found"]
    return "\n".join([*markdown(header, cells), "", *summaries])


def _ablation_names(rows: list[dict[str, Any]], full: str) -> list[str]:
    """`full`'s ablation rows (`full-no-PART`) at their first seed, sorted."""
    return sorted(r["name"] for r in rows
                  if r["name"].startswith(f"{full}-no-") and not re.search(r"-seed(_offset)?\d+$", r["name"]))


def recipe_ablation_table(rows: list[dict[str, Any]], full: str) -> str:
    """The recipe `full`, then each `full-no-PART` row that ran: the keys of the recipe it set back
    to their defaults (with the value it ran), and what the run gave."""
    by_name = {r["name"]: r for r in rows}
    if full not in by_name:
        return ""
    recipe = by_name[full]["params"]
    cells = [[f"`{full}`", "– (the recipe)", *_run_cells(by_name[full])]]
    for name in _ablation_names(rows, full):
        r = by_name[name]
        undone = [k for k in recipe if r["params"].get(k) != recipe[k]]
        cells.append([f"`{name}`", ", ".join(f"{k.split('.')[-1]}={r['full_params'].get(k)}" for k in undone),
                      *_run_cells(r)])
    return "\n".join(markdown(["experiment", "undone: back to the default", *RUN_HEADER], cells))


def ablation_seeds_table(rows: list[dict[str, Any]], full: str) -> str:
    """The recipe `full` and each of its ablation rows that ran at more than one correspondence
    seed (`NAME-seedN`): the test transfer and updates at each seed, the mean over the seeds with
    a 95% interval of that mean."""
    cells = []
    for name in (full, *_ablation_names(rows, full)):
        runs = [r for r in seed_runs(rows, name) if r.get("evaluate")]
        if len(runs) < 2:
            continue
        s = interval([r["evaluate"]["transfer_mean_reward"] for r in runs])
        at_seeds = ", ".join(f"{run_param(r, 'correspondence.seed_offset')}: "
                             f"{r['evaluate']['transfer_mean_reward']:.2f} "
                             f"({cell((r.get('correspondence') or {}).get('steps'))})" for r in runs)
        mean = f"**{s['mean']:.2f}** [{s['ci95_low']:.2f}, {s['ci95_high']:.2f}]"
        cells.append([f"`{name}`", at_seeds, mean, f"{s['min']:.2f}"])
    header = ["experiment", "seed: test transfer (updates)", "mean [95% interval]", "lowest"]
    return ("\n".join(markdown(header, cells)) if cells
            else f"(No row of `{full}` has run at more than one correspondence seed.)")


def _found(c: dict[str, Any]) -> str:
    """What a structured G_T learned: its affine matrix, and how many pixels the true inverse's are."""
    parts = []
    if c.get("angle_degrees") is not None:
        parts.append(f"angle {c['angle_degrees']:+.1f}°")
    if c.get("affine_theta"):
        parts.append("theta " + "; ".join(" ".join(f"{v:g}" for v in row) for row in c["affine_theta"]))
    if c.get("intensity_levels"):
        parts.append("grey levels " + ("falling" if list(c["intensity_levels"].values())[0]
                                       > list(c["intensity_levels"].values())[-1] else "rising"))
    if c.get("true_inverse_exact_fraction") is not None:
        parts.append(f"{100 * c['true_inverse_exact_fraction']:.0f}% of pixels exact")
    return ", ".join(parts) or "–"


def named_runs_table(rows: list[dict[str, Any]], names: tuple[str, ...]) -> str:
    """The runs `names` (those collected), in that order: task, what the run gave, what G_T found."""
    by_name = {r["name"]: r for r in rows}
    cells = [[f"`{n}`", str(by_name[n]["params"].get("target.transform")),
              str(by_name[n]["params"].get("correspondence.generator")), *_run_cells(by_name[n]),
              _found(by_name[n].get("correspondence") or {})] for n in names if n in by_name]
    return "\n".join(markdown(["experiment", "target", "generator", *RUN_HEADER, "G_T found"], cells))
