"""Stage finetune_<arm>: learn the target task from the arm's start (transfer: Q_S∘G_T with G_T
fixed; naive: Q_S; scratch: a new network) on one budget; write the model and the curve."""

from __future__ import annotations

from ktrl.checkpoint import Checkpointer
from ktrl.cli import run_stage, stage_parser
from ktrl.config import section_dict
from ktrl.finetune import ARMS, finetune
from ktrl.formats.registry import check_model_fits, load_generator, load_qnetwork, save_qnetwork
from ktrl.io import write_csv, write_json
from ktrl.params import load_params
from ktrl.resources import MODEL_STAGE_BYTES, require_free_disk
from ktrl.runtime import make_rngs, resolve_device, seed_everything
from ktrl.seeds import FINETUNE

CURVE_COLUMNS = ["step", "games", "reward", "seconds", "eps", "loss"]


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--arm", choices=ARMS, required=True)
    parser.add_argument("--q-source", help="the source Q-network (arms transfer and naive)")
    parser.add_argument("--g-target", help="the target generator G_T (arm transfer)")
    parser.add_argument("--model", required=True)
    parser.add_argument("--metrics", required=True)
    parser.add_argument("--curve", required=True)
    args = parser.parse_args(argv)
    if args.arm != "scratch" and not args.q_source:
        parser.error(f"--arm {args.arm} needs --q-source")
    if args.arm == "transfer" and not args.g_target:
        parser.error("--arm transfer needs --g-target")
    params = load_params(args.params)
    require_free_disk(args.model, MODEL_STAGE_BYTES, f"finetune_{args.arm}")
    device = resolve_device(params.device)
    seed_everything(params.seed)  # a new network (arm scratch) draws its weights from here
    seed = FINETUNE.seed(params.seed)  # the arms' games: played by no other stage (ktrl.seeds)
    rngs = make_rngs(seed)
    q_net = (check_model_fits(args.q_source, *load_qnetwork(args.q_source, device), params.env)
             if args.q_source else None)
    g_t = load_generator(args.g_target, device) if args.arm == "transfer" else None
    key = {"arm": args.arm, "seed": params.seed, "env": section_dict(params.env),
           "source": section_dict(params.source), "target": section_dict(params.target),
           "finetune": section_dict(params.finetune)}
    deps = [d for d in (args.q_source, args.g_target if args.arm == "transfer" else None) if d]
    ckpt = Checkpointer(f"finetune_{args.arm}", key, deps)
    result = finetune(params, args.arm, seed, rngs, device, ckpt, q_net, g_t)
    curve = [p for p in result.log.curve if p["games"] > 0]
    metrics = {"arm": args.arm, "env_steps": result.log.steps, "games": result.log.games,
               "stopped_early": result.log.steps < params.finetune.total_steps,
               "final_window_reward": curve[-1]["reward"] if curve else None,
               "wall_seconds": round(result.log.seconds, 1), **result.phase_metrics(),
               "input": "G_T(s)" if args.arm == "transfer" else "s"}
    save_qnetwork(args.model, result.net, {"game": params.env.game, "transform": params.target.transform,
                                       **metrics})
    write_csv(args.curve, curve, CURVE_COLUMNS)
    write_json(args.metrics, metrics)
    ckpt.clear()


if __name__ == "__main__":
    run_stage(main)
