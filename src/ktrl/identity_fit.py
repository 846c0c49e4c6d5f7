"""Diagnostic, not part of the method: can a frame generator carry what Q_S needs, when it is told
the answer?

It trains a generator of `correspondence` (kind, filters, blocks, downsampling) on the identity map
alone: (motion-weighted) L1 between G(s) and s on the states of a target memory whose transform is
the identity, then lets argmax_a Q_S(G(s), a) play the target task. A score near the source's means
the network is able to draw the ball where Q_S needs it, so a failed Experiment 1 is the
objective's, not the network's.

    python -m ktrl.identity_fit --params P --memory M --updates 1200 --evals 3
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from ktrl.cli import run_stage, stage_parser
from ktrl.config import Params
from ktrl.correspondence import TargetTask, evaluate_transfer
from ktrl.errors import KtError
from ktrl.formats.registry import load_qnetwork, state_format
from ktrl.gan_losses import motion_weights
from ktrl.memory import read_memory
from ktrl.params import load_params
from ktrl.play import Transitions
from ktrl.runtime import bf16_autocast, seed_everything
from ktrl.seeds import SELECTION
from ktrl.unit_range import to_unit


@dataclass(frozen=True)
class FitPoint:
    update: int
    l1: float
    mean_reward: float
    seconds: float


def identity_fit(params: Params, q_net: torch.nn.Module, mem: Transitions, rng: np.random.Generator,
                 updates: int, evals: int, games: int, lr: float = 0.001) -> list[FitPoint]:
    """Fit G(s) = s for `updates` steps (batches drawn from `rng`, G's weights from torch's global
    generator); play `games` games at `evals` evenly spaced points."""
    fmt = state_format(params.env)
    if not fmt.pictured:
        raise KtError(f"env.game: identity_fit is for tasks whose states are pictures, "
                      f"not {params.env.game!r}")
    if params.target.transform != "identity":
        raise KtError(f"target.transform: identity_fit needs identity, not {params.target.transform!r}")
    cfg = params.correspondence
    g = fmt.generator(cfg, mem.obs.shape[1:])
    opt = torch.optim.Adam(g.parameters(), lr, betas=(cfg.beta1, cfg.beta2))
    every = max(1, updates // max(1, evals))
    points, start = [], time.perf_counter()
    for step in range(1, updates + 1):
        x = to_unit(torch.from_numpy(mem.obs[rng.integers(0, len(mem.action), cfg.batch_size)]))
        with bf16_autocast(x.device, cfg.bf16):
            y = g(x).float()
        loss = (motion_weights(x, cfg.cycle_change_weight) * (y - x).abs()).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % every == 0 or step == updates:
            scores = evaluate_transfer(q_net, g, TargetTask.of(params), games, min(games, cfg.eval_envs),
                                       SELECTION.seed(params.seed, step, games), torch.device("cpu"))
            points.append(FitPoint(step, float(loss.detach()), float(np.mean(scores)),
                                   time.perf_counter() - start))
    return points


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--q-source", default="models/q_source.pt")
    parser.add_argument("--memory", required=True, help="a target memory collected with transform identity")
    parser.add_argument("--updates", type=int, default=1200)
    parser.add_argument("--evals", type=int, default=3)
    parser.add_argument("--games", type=int, default=4)
    args = parser.parse_args(argv)
    params = load_params(args.params)
    q_net, _ = load_qnetwork(args.q_source, "cpu")
    mem, _ = read_memory(args.memory, expect={"role": "target", "transform": "identity"})
    c = params.correspondence
    print(f"{c.generator} {c.filters}x{c.blocks}, downsampling {c.downsampling}, "
          f"cycle_change_weight {c.cycle_change_weight}, batch {c.batch_size}")
    rngs = seed_everything(params.seed)
    for p in identity_fit(params, q_net, mem, rngs.numpy, args.updates, args.evals, args.games):
        print(f"update {p.update:6d}  l1 {p.l1:.4f}  mean reward over {args.games} games "
              f"{p.mean_reward:6.2f}  ({p.seconds:.0f} s)", flush=True)


if __name__ == "__main__":
    run_stage(main)
