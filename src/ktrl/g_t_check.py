"""How close a learned G_T comes to undoing the target transform, on paired states: the source task
and the target task played side by side from the same seeds with the same actions, so that each
target state t is T(s) of a known source state s.

    python -m ktrl.g_t_check --preset NAME --q-source Q --g-target G [--steps 300] [--out X.json]
                             [--dead-zone Z] [--still-gate]

Q_S acts epsilon-greedily (evaluate.epsilon) on s, in `evaluate.num_envs` games from the
illustration seeds. It prints, over every step:
- how often argmax Q_S(G_T(t)) is argmax Q_S(s), beside argmax Q_S(t) (no G_T): whether Q_S
  acts on G_T's states as on the source's;
- the mean absolute error |G_T(t) - s| in [0, 1] units, over every element of the state, over
  the elements the transform changed (t != s: a distractor, for Breakout's variants), over the
  elements of s that changed since the last step (a ball, a paddle) and over the rest.
`--dead-zone Z` checks a resnet_skip G_T with the dead zone Z (correspondence.dead_zone) in place
of its own: how much of its error is a faint change over the whole frame. The dead zone in use,
given or the file's own, is printed and recorded. `--still-gate` checks G_T behind the gate of
`evaluate.still_gate` (ktrl.still_gate): its change kept only where the frame stack is still; a
preset or params that set `evaluate.still_gate` check it so, as `evaluate` plays it.
A target task that is not the source seen through a map (another `target.env`) gets a one-line
error at the first step whose rewards differ.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from ktrl.cli import run_stage, stage_parser
from ktrl.config import Params
from ktrl.cyclegan import with_dead_zone
from ktrl.errors import KtError
from ktrl.formats.registry import check_model_fits, load_generator, load_qnetwork, state_format
from ktrl.io import write_json
from ktrl.params import load_params
from ktrl.play import epsilon_greedy, greedy_policy
from ktrl.presets import PRESETS, preset_params
from ktrl.runtime import resolve_device
from ktrl.seeds import ILLUSTRATION
from ktrl.still_gate import still_gated
from ktrl.unit_range import to_unit

PARTS = ("every element", "changed by the transform", "moving in s", "the rest")


def _errors(s: np.ndarray, t: np.ndarray, g: torch.Tensor, last: np.ndarray) -> dict[str, tuple[float, int]]:
    """(sum of |G_T(t) - s|, count) over each part of PARTS, for one step's states."""
    err = (g.float().cpu() - to_unit(torch.from_numpy(s))).abs().numpy()
    changed, moving = t != s, s != last
    masks = {"every element": np.ones_like(changed), "changed by the transform": changed,
             "moving in s": moving & ~changed, "the rest": ~moving & ~changed}
    return {k: (float(err[m].sum()), int(m.sum())) for k, m in masks.items()}


def check(params: Params, q_net: torch.nn.Module, g_t: torch.nn.Module, device: torch.device,
          steps: int) -> dict[str, Any]:
    """The agreement of Q_S's actions and G_T's errors over `steps` steps of paired games."""
    fmt, n, seed = state_format(params.env), params.evaluate.num_envs, ILLUSTRATION.seed(params.seed)
    q_net.eval()
    mapped = fmt.stream_map(g_t.eval(), device)
    act = greedy_policy(q_net, device)
    with fmt.open_envs(params.env, n, seed) as source, \
            fmt.open_envs(params.env, n, seed, params.target) as target:
        # Explores around the greedy actions of this step, already computed (a_s), not again.
        policy = epsilon_greedy(lambda _: a_s, params.evaluate.epsilon, source.n_actions,
                                np.random.default_rng(seed))
        s, t = source.reset(), target.reset()
        last, sums = s, {k: [0.0, 0] for k in PARTS}
        same_g = same_t = 0
        for step in range(steps):
            with torch.no_grad():
                g = mapped(t)
                a_s = act(s)
                same_g += int((q_net(g).argmax(1).cpu().numpy() == a_s).sum())
            same_t += int((act(t) == a_s).sum())
            for k, (total, count) in _errors(s, t, g, last).items():
                sums[k][0] += total
                sums[k][1] += count
            actions = policy(s)
            a, b = source.step(actions), target.step(actions)
            if not np.array_equal(a.reward, b.reward) or not np.array_equal(a.terminated, b.terminated):
                raise KtError(f"target: step {step} of the paired games scored differently on the target "
                              "task; it is not the source task seen through a map")
            last, s, t = s, a.obs, b.obs
    states = steps * n
    return {"game": params.env.game, "transform": params.target.transform, "states": states,
            "seed": seed, "epsilon": params.evaluate.epsilon,
            "same_action_through_g_t": same_g / states, "same_action_without_g_t": same_t / states,
            "mean_abs_error": {k: (v[0] / v[1] if v[1] else None) for k, v in sums.items()},
            "share_of_elements": {k: v[1] / sums["every element"][1] for k, v in sums.items()}}


def report(r: dict[str, Any]) -> str:
    """The check as printed: one line of actions, then the errors per part."""
    lines = [f"{r['game']} through {r['transform']}: {r['states']} paired states from seed {r['seed']}, "
             f"Q_S epsilon {r['epsilon']} on s"
             + (f", G_T's dead zone {r['dead_zone']:g}" if "dead_zone" in r else "")
             + (", behind the still gate" if r.get("still_gate") else ""),
             f"argmax Q_S the same as on s: through G_T {r['same_action_through_g_t']:.3f}, "
             f"without G_T {r['same_action_without_g_t']:.3f}",
             "mean |G_T(t) - s| in [0, 1]:"]
    for k in PARTS:
        e = r["mean_abs_error"][k]
        share = r["share_of_elements"][k]
        lines.append(f"  {k:26s} {'–' if e is None else f'{e:.4f}'}  ({share:.4f} of the elements)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--preset", choices=sorted(PRESETS), help="params.yaml with this preset applied")
    parser.add_argument("--q-source", default="models/q_source.pt")
    parser.add_argument("--g-target", default="models/g_target.pt")
    parser.add_argument("--steps", type=int, default=300, help="steps of each of evaluate.num_envs games")
    parser.add_argument("--out", type=Path, help="a JSON file of the figures")
    parser.add_argument("--dead-zone", type=float, help="a resnet_skip G_T's dead zone in place of its own")
    parser.add_argument("--still-gate", action="store_true",
                        help="G_T's change only where the frame stack is still (evaluate.still_gate)")
    args = parser.parse_args(argv)
    if args.steps < 1:
        raise KtError(f"--steps: {args.steps}; give at least 1")
    if args.dead_zone is not None and not 0.0 <= args.dead_zone < 1.0:
        raise KtError(f"--dead-zone: {args.dead_zone}; give a value in [0, 1)")
    params = preset_params(args.preset, args.params) if args.preset else load_params(args.params)
    device = resolve_device(params.device)
    q_net = check_model_fits(args.q_source, *load_qnetwork(args.q_source, device), params.env)
    g_t = load_generator(args.g_target, device)
    if args.dead_zone is not None:
        g_t = with_dead_zone(g_t, g_t.arch["kind"], state_format(params.env), args.dead_zone)
    zone = args.dead_zone if args.dead_zone is not None else g_t.arch.get("dead_zone")
    gate = args.still_gate or params.evaluate.still_gate
    if gate:
        g_t = still_gated(g_t, state_format(params.env), "--still-gate" if args.still_gate else
                          "evaluate.still_gate")
    r = check(params, q_net, g_t, device, args.steps)
    if zone is not None:
        r["dead_zone"] = zone
    if gate:
        r["still_gate"] = True
    print(report(r))
    if args.out:
        write_json(args.out, r)


if __name__ == "__main__":
    run_stage(main)
