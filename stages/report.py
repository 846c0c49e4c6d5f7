"""Stage report: the figures of metrics/figures/report/, metrics/results.md and
metrics/ablation.md from this run's metrics and the collected experiments, and a GIF of
argmax_a Q_S(G_T(s), a) playing the target task beside the frames it saw."""

from __future__ import annotations

from ktrl.cli import run_stage, stage_parser
from ktrl.formats.registry import state_format
from ktrl.movie import MOVIE, write_movie
from ktrl.params import load_params
from ktrl.report import render
from ktrl.runtime import resolve_device, seed_everything


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--q-source", required=True)
    parser.add_argument("--g-target", required=True)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    seed_everything(params.seed)
    paths = render()
    if params.report.movie_steps > 0 and state_format(params.env).pictured:
        paths.append(write_movie(params, args.q_source, args.g_target, MOVIE, params.report.movie_steps,
                                 str(resolve_device(params.device)), params.evaluate.still_gate))
    print("\n".join(str(p) for p in paths))


if __name__ == "__main__":
    run_stage(main)
