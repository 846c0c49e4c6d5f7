"""Stage train_env_model: learn F_S on M_S with a held-out split; write the model, metrics and a
strip of predicted beside real frames."""

from __future__ import annotations

import numpy as np

from ktrl.checkpoint import Checkpointer
from ktrl.cli import run_stage, stage_parser
from ktrl.config import section_dict
from ktrl.env_model_fit import split_indices
from ktrl.formats.registry import save_env_model, state_format
from ktrl.images import save_png
from ktrl.io import write_json
from ktrl.memory import read_memory
from ktrl.params import load_params
from ktrl.resources import MODEL_STAGE_BYTES, require_free_disk
from ktrl.runtime import resolve_device, seed_everything


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--memory", required=True)
    parser.add_argument("--model", required=True)
    parser.add_argument("--metrics", required=True)
    parser.add_argument("--strip", required=True)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    require_free_disk(args.model, MODEL_STAGE_BYTES, "train_env_model")
    device = resolve_device(params.device)
    fmt = state_format(params.env)
    data, attrs = read_memory(args.memory, expect={"role": "source", "state_format": fmt.name})
    c = params.env_model
    ckpt = Checkpointer("train_env_model", {"seed": params.seed, "env_model": section_dict(c)}, [args.memory])
    rngs = seed_everything(params.seed)
    split = split_indices(len(data.action), c.val_fraction, rngs.numpy)
    model, metrics = fmt.train_env_model(data, split, int(attrs["n_actions"]), c, device, rngs.numpy, ckpt)
    val = split[1]
    show = val[np.linspace(0, len(val) - 1, min(fmt.layout.transitions, len(val))).astype(int)]
    save_env_model(args.model, model, {k: v for k, v in metrics.items() if k != "history"})
    save_png(args.strip, fmt.env_model_picture(model, data, show, device),
             title=f"F_S on {len(show)} held-out transitions: held-out L1 {metrics['val_l1']:.2e}, "
                   f"copying s_t {metrics['copy_baseline_val_l1']:.2e}", rows=fmt.layout.env_model_rows)
    write_json(args.metrics, metrics)
    ckpt.clear()


if __name__ == "__main__":
    run_stage(main)
