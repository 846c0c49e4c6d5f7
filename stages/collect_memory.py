"""Stages collect_source_memory and collect_target_memory: write M_S or M_T as a zarr store."""

from __future__ import annotations

from ktrl.cli import run_stage, stage_parser
from ktrl.collect import SEED_OFFSET, collect_memory
from ktrl.io import dir_bytes, write_json
from ktrl.memory import write_memory
from ktrl.params import load_params
from ktrl.resources import memory_store_bytes, require_free_disk
from ktrl.runtime import make_rngs, resolve_device, seed_everything


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--role", choices=["source", "target"], required=True)
    parser.add_argument("--out", required=True, help="the zarr store to write")
    parser.add_argument("--metrics", required=True)
    parser.add_argument("--model", help="Q_S, for the source memory")
    args = parser.parse_args(argv)
    params = load_params(args.params)
    require_free_disk(args.out, memory_store_bytes(params.memory.transitions), f"the {args.role} memory")
    device = resolve_device(params.device)
    seed_everything(params.seed)
    rng = make_rngs(params.seed + SEED_OFFSET[args.role]).numpy
    data, attrs, scores = collect_memory(params, args.role, rng, device, args.model)
    write_memory(args.out, data, attrs, params.memory.chunk_transitions)
    role = args.role
    write_json(args.metrics, {
        f"{role}_transitions": int(len(data.action)),
        f"{role}_bytes": dir_bytes(args.out),
        f"{role}_games_ended": len(scores),
        f"{role}_mean_game_score": round(sum(scores) / len(scores), 3) if scores else None,
        f"{role}_policy": attrs["policy"],
        f"{role}_epsilon": attrs["epsilon"],
    })


if __name__ == "__main__":
    run_stage(main)
