"""Stage compare_finetune: steps to the threshold for each arm and the training time saved by the
correspondence, from the three learning curves."""

from __future__ import annotations

import csv
from pathlib import Path

from ktrl.cli import run_stage, stage_parser
from ktrl.errors import KtError
from ktrl.finetune import ARMS, compare_arms
from ktrl.io import write_json
from ktrl.params import load_params
from ktrl.resources import MB, require_free_disk


def read_curve(path: str) -> list[dict]:
    p = Path(path)
    if not p.is_file():
        raise KtError(f"{p}: learning curve not found (run: dvc repro)")
    with p.open() as fh:
        rows = list(csv.DictReader(fh))
    try:
        return [{"step": int(r["step"]), "games": int(r["games"]), "reward": float(r["reward"])}
                for r in rows]
    except (KeyError, ValueError, TypeError):
        raise KtError(f"{p}: not a learning curve (needs columns step, games, reward)") from None


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    for arm in ARMS:
        parser.add_argument(f"--{arm}", required=True, help=f"curve of arm {arm}")
    parser.add_argument("--metrics", required=True)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    require_free_disk(args.metrics, MB, "compare_finetune")
    curves = {arm: read_curve(getattr(args, arm)) for arm in ARMS}
    write_json(args.metrics, compare_arms(curves, params.finetune.threshold, params.finetune.total_steps))


if __name__ == "__main__":
    run_stage(main)
