"""Stage train_source: learn Q_S on the source task; write the model, metrics and curve."""

from __future__ import annotations

from ktrl.checkpoint import Checkpointer
from ktrl.cli import run_stage, stage_parser
from ktrl.config import section_dict
from ktrl.formats.registry import save_qnetwork
from ktrl.io import write_csv, write_json
from ktrl.params import load_params
from ktrl.resources import MODEL_STAGE_BYTES, require_free_disk
from ktrl.runtime import resolve_device, seed_everything
from ktrl.source import train_source

CURVE_COLUMNS = ["step", "games", "reward", "seconds", "eps", "loss"]


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--model", required=True)
    parser.add_argument("--metrics", required=True)
    parser.add_argument("--curve", required=True)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    require_free_disk(args.model, MODEL_STAGE_BYTES, "train_source")
    device = resolve_device(params.device)
    rngs = seed_everything(params.seed)
    key = {"seed": params.seed, "env": section_dict(params.env), "source": section_dict(params.source)}
    ckpt = Checkpointer("train_source", key)
    outcome = train_source(params, rngs, device, ckpt)
    save_qnetwork(args.model, outcome.net, {"game": params.env.game, "algo": params.source.algo,
                                            "eval_epsilon": params.source.eval_epsilon, **outcome.metrics})
    write_csv(args.curve, outcome.curve, CURVE_COLUMNS)
    write_json(args.metrics, outcome.metrics)
    ckpt.clear()


if __name__ == "__main__":
    run_stage(main)
