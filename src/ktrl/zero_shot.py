"""Q_S on changed tasks with no correspondence at all: its score on the target task of each
transform, its states as they are, beside Q_S on its own task and random play, over the test games
of `evaluate` (the same seeds, the same epsilon). The collapse that a correspondence has to undo.

    python -m ktrl.zero_shot --preset breakout --q-source Q --transforms constant_rectangle,moving_square
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ktrl.cli import run_stage, stage_parser
from ktrl.evaluation import zero_shot, zero_shot_table
from ktrl.formats.registry import check_model_fits, check_params, load_qnetwork
from ktrl.io import write_json
from ktrl.params import load_params
from ktrl.presets import PRESETS, preset_params
from ktrl.runtime import resolve_device, seed_everything
from ktrl.seeds import TEST


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--preset", choices=sorted(PRESETS), help="params.yaml with this preset applied")
    parser.add_argument("--q-source", default="models/q_source.pt")
    parser.add_argument("--transforms", required=True, help="target transforms, comma-separated")
    parser.add_argument("--out", type=Path, help="a JSON file of every game's score")
    args = parser.parse_args(argv)
    params = preset_params(args.preset, args.params) if args.preset else load_params(args.params)
    transforms = [t.strip() for t in args.transforms.split(",") if t.strip()]
    for spec in transforms:  # every spec checked before the first game
        check_params(dataclasses.replace(params, target=dataclasses.replace(params.target, transform=spec)),
                     "--transforms: ")
    device = resolve_device(params.device)
    seed_everything(params.seed)
    q_net = check_model_fits(args.q_source, *load_qnetwork(args.q_source, device), params.env)
    test_seed = TEST.seed(params.seed, 0, params.evaluate.games)
    scores = zero_shot(params, q_net, device, test_seed, transforms)
    print(f"{params.env.game}, {params.evaluate.games} test games from seed {test_seed}, epsilon "
          f"{params.evaluate.epsilon}")
    print(zero_shot_table(scores))
    if args.out:
        write_json(args.out, {"game": params.env.game, "test_seed": test_seed, "scores": scores})


if __name__ == "__main__":
    run_stage(main)
