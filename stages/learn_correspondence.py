"""Stage learn_correspondence: learn G_T with the RL-specific CycleGAN; keep the G_T that plays
the target task best; write it, its metrics, plot data and image strips."""

from __future__ import annotations

from pathlib import Path

from ktrl.checkpoint import Checkpointer
from ktrl.cli import run_stage, stage_parser
from ktrl.config import section_dict
from ktrl.correspondence import TargetTask, learn_correspondence, stop_score
from ktrl.cyclegan import TERMS, LossSettings
from ktrl.formats.registry import (
    check_model_fits,
    load_env_model,
    load_qnetwork,
    save_generator,
    state_format,
)
from ktrl.images import save_png
from ktrl.io import atomic_path, write_csv, write_json
from ktrl.memory import read_memory
from ktrl.params import load_params
from ktrl.resources import MODEL_STAGE_BYTES, require_free_disk
from ktrl.runtime import resolve_device, seed_everything

LOSS_COLUMNS = ["step", *TERMS, "total", "d"]


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    for name in ("q_source", "env_model", "source_memory", "target_memory", "model", "metrics",
                 "eval_curve", "loss_curve", "strips"):
        parser.add_argument("--" + name.replace("_", "-"), dest=name, required=True)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    require_free_disk(args.model, MODEL_STAGE_BYTES, "learn_correspondence")
    device = resolve_device(params.device)
    q_net, q_meta = load_qnetwork(args.q_source, device)
    q_net = check_model_fits(args.q_source, q_net, q_meta, params.env)
    env_model = check_model_fits(args.env_model, load_env_model(args.env_model, device), {}, params.env)
    fmt = state_format(params.env)
    mem_s, _ = read_memory(args.source_memory, expect={"role": "source", "state_format": fmt.name})
    mem_t, attrs_t = read_memory(args.target_memory, expect={"role": "target",
                                                             **fmt.target_expect(params.target)})
    seed = params.seed + params.correspondence.seed_offset
    key = {"seed": seed, "lambdas": [params.lambda_cyc, params.lambda_q, params.lambda_m],
           "env": section_dict(params.env), "target": section_dict(params.target),
           "correspondence": section_dict(params.correspondence)}
    deps = [args.q_source, args.env_model, args.source_memory, args.target_memory]
    ckpt = Checkpointer("learn_correspondence", key, deps)
    rngs = seed_everything(seed, device)  # after loading: the generators' weights draw from here
    out = learn_correspondence(params.correspondence, LossSettings.of(params), TargetTask.of(params),
                               seed, rngs, q_net, env_model, mem_s, mem_t, device, ckpt,
                               attrs_t=attrs_t, stop_score=stop_score(params.correspondence, q_meta))
    with atomic_path(args.strips) as tmp:
        tmp.mkdir()
        evals = {e["step"]: e for e in out.eval_curve}
        games = ("one game from each start" if params.correspondence.eval_starts
                 else f"{params.correspondence.eval_games} games")
        for step, image in out.strips:
            e = evals.get(step, {})
            angle = f", angle {e['angle']:.2f} deg" if "angle" in e else ""
            score = e.get("eval_reward", float("nan"))
            title = (f"{params.correspondence.generator} G_T, update {step}: Q_S(G_T(s)) scores "
                     f"{score:.1f} over {games}{angle}")
            save_png(Path(tmp) / f"step_{step:06d}.png", image, scale=fmt.layout.mapping_scale, title=title,
                     rows=fmt.layout.mapping_rows)
    save_generator(args.model, out.best_g_t, {
        "generator": params.correspondence.generator, "target_transform": params.target.transform,
        "lambda_cyc": params.lambda_cyc, "lambda_q": params.lambda_q, "lambda_m": params.lambda_m,
        **out.metrics})
    write_csv(args.eval_curve, out.eval_curve, list(out.eval_curve[0]))
    # No point when learning stopped at update 0 (eval_at_start): the header alone.
    write_csv(args.loss_curve, out.loss_curve, list(out.loss_curve[0]) if out.loss_curve else LOSS_COLUMNS)
    write_json(args.metrics, out.metrics)
    ckpt.clear()


if __name__ == "__main__":
    run_stage(main)
