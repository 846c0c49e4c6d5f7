"""Stage evaluate: the transferred policy argmax_a Q_S(G_T(s), a) on the target task over many
games, beside the random policy, Q_S without the correspondence, and Q_S on its own task."""

from __future__ import annotations

from ktrl.checkpoint import Checkpointer
from ktrl.cli import run_stage, stage_parser
from ktrl.config import section_dict
from ktrl.evaluation import evaluate_policies, summarize
from ktrl.formats.registry import check_model_fits, load_generator, load_qnetwork, state_format
from ktrl.io import write_json
from ktrl.params import load_params
from ktrl.resources import MB, require_free_disk
from ktrl.runtime import resolve_device, seed_everything
from ktrl.seeds import TEST
from ktrl.still_gate import still_gated


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--q-source", required=True)
    parser.add_argument("--g-target", required=True)
    parser.add_argument("--metrics", required=True)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    require_free_disk(args.metrics, MB, "evaluate")
    device = resolve_device(params.device)
    seed_everything(params.seed)
    q_net = check_model_fits(args.q_source, *load_qnetwork(args.q_source, device), params.env)
    g_t = load_generator(args.g_target, device)
    if params.evaluate.still_gate:
        g_t = still_gated(g_t, state_format(params.env))
    key = {"seed": params.seed, "env": section_dict(params.env), "target": section_dict(params.target),
           "evaluate": section_dict(params.evaluate)}
    ckpt = Checkpointer("evaluate", key, [args.q_source, args.g_target])
    # The test games: no other stage plays these seeds (ktrl.seeds).
    test_seed = TEST.seed(params.seed, 0, params.evaluate.games)
    scores = evaluate_policies(params, q_net, g_t, device, test_seed, ckpt)
    write_json(args.metrics, {**summarize(scores), "test_seed": test_seed})
    ckpt.clear()


if __name__ == "__main__":
    run_stage(main)
