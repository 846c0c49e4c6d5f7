"""Stage train_env_model: learn F_S on M_S with a held-out split; write the model, metrics and a
strip of predicted beside real frames."""

from __future__ import annotations

import numpy as np
import torch

from ktrl.checkpoint import Checkpointer
from ktrl.cli import run_stage, stage_parser
from ktrl.config import load_params, section_dict
from ktrl.env_model import EnvModelSettings, save_env_model, split_indices, train_env_model
from ktrl.images import frames_grid, save_png
from ktrl.io import write_json
from ktrl.memory import read_memory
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
    seed_everything(params.seed)
    data, attrs = read_memory(args.memory, expect={"role": "source"})
    c = params.env_model
    settings = EnvModelSettings(c.filters, c.blocks, c.epochs, c.batch_size, c.lr, c.val_fraction,
                                c.change_weight, c.dead_zone, c.bf16)
    ckpt = Checkpointer("train_env_model", {"seed": params.seed, "env_model": section_dict(c)}, [args.memory])
    model, metrics = train_env_model(data, int(attrs["n_actions"]), settings, device, params.seed, ckpt)
    _, val = split_indices(len(data.action), c.val_fraction, np.random.default_rng(params.seed))
    show = val[np.linspace(0, len(val) - 1, min(6, len(val))).astype(int)]
    with torch.no_grad():
        pred = model.new_frame(torch.from_numpy(data.obs[show]).to(device),
                               torch.from_numpy(data.action[show]).to(device))
    rows = [data.obs[show][:, -1], data.next_obs[show][:, -1],
            (pred[:, 0].float().cpu().numpy() * 255).round().astype(np.uint8)]
    save_env_model(args.model, model, {k: v for k, v in metrics.items() if k != "history"})
    save_png(args.strip, frames_grid(rows))
    write_json(args.metrics, metrics)
    ckpt.clear()


if __name__ == "__main__":
    run_stage(main)
