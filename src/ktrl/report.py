"""The report: PNG figures and the results tables, from metrics/ and the plot data.

    dvc repro report                the stage (stages/report.py): `render` and the GIF of the
                                    transferred agent, rerun whenever a metric or a model changed
    python -m ktrl.report render    metrics/figures/report/*.png, the results table in
                                    metrics/results.md and the frame experiments' ablation table
                                    in metrics/ablation.md
    python -m ktrl.report results   the default run's and the headline experiments' rows into
                                    docs/results.md, between its result markers
    python -m ktrl.report pages     the blocks of the docs pages that the committed metrics make
                                    (ktrl.report_pages; tests/test_report.py checks them)
    python -m ktrl.report           render, then results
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
import json
import os
import sys
from pathlib import Path
from typing import Any

from ktrl.errors import KtError
from ktrl.io import atomic_path
from ktrl.report_collect import METRICS, collect_experiments, load_rows, of_default_game
from ktrl.report_figures import render_figures, source_runs_figure
from ktrl.report_pages import markers, write_block, write_pages
from ktrl.report_tables import ablation_table, finetune_table, results_table, source_table
from ktrl.sweeps import SWEEPS
from ktrl.sweeps import table as sweep_table

RESULTS, ABLATION = METRICS / "results.md", METRICS / "ablation.md"
RESULTS_PAGE = Path("docs/results.md")
START, END = markers("results")

# The rows of docs/results.md's table beside the default run: the paper's experiments and the
# vector-state one (metrics/results.md has every experiment and every sweep).
HEADLINE = ("cartpole", "exp1", "exp1-fw-800", "exp2-gan", "exp2-cyclegan", "exp2-resnet", "exp2-rr-fw",
            "affine-rot90", "affint-rot90-invert-joint")


def _tables(rows: list[dict[str, Any]]) -> str:
    """The results table of `rows`, then the fine-tuning tables of the default run and of each
    experiment of another game that has its own."""
    table = results_table(rows) + "\n\n" + finetune_table()
    for r in rows:
        if not of_default_game(r["params"]) and r.get("finetune"):
            table += "\n\n" + finetune_table(r["finetune"], f"{r['params'].get('env.game')} through a "
                                                           f"{r['params'].get('target.transform')} "
                                                           f"(experiment {r['name']})")
    return table


def headline_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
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


def write_results_page(results: Path = RESULTS, page: Path = RESULTS_PAGE) -> Path:
    """The results table of the default run and the HEADLINE experiments into `page`, with a
    pointer to metrics/results.md (rendered first: `render`), which has them all."""
    if not results.is_file():
        raise KtError(f"{results}: not found (run `dvc repro report` or `python -m ktrl.report render`)")
    rows = [r for r in load_rows() if r.get("correspondence")]
    others = len(rows) - len(headline_rows(rows))
    text = _tables(headline_rows(rows))
    if others or list(SWEEPS.glob("*.json")):
        link = Path(os.path.relpath(results, page.parent)).as_posix()
        text += (f"\n\nEvery experiment ({others} more) and every sweep's table: "
                 f"[{results.as_posix()}]({link}).")
    write_block(page, "results", text)
    return page


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", nargs="?", default="all",
                        choices=["all", "render", "results", "pages", "collect"])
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
        if args.command in ("all", "results"):
            paths.append(write_results_page())
        if args.command == "pages":
            paths += write_pages()
        print("\n".join(str(p) for p in paths))
    except KtError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()

