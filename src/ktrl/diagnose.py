"""Diagnosis of the correspondence learner on trained Q_S, F_S and memories (frame tasks): what each
loss term pushes, what a discriminator can tell apart, and what L_Q can resolve.

    python -m ktrl.diagnose [--params params.yaml] [--disc-steps 300]

It prints three things, at the params' correspondence settings:
1. the gradient norm on G_T's weights of each weighted loss term at the start of learning (after
   the angle search of a rotation layer), averaged over a few batches; L_Q beside the same term
   with Q_S's head in bf16 (the learner before its head ran in fp32);
2. how well a fresh discriminator of the params' size, trained `--disc-steps` steps, separates
   held-out real source states from (a) target states mapped by the exact inverse of the target
   transform (a perfect G_T, read from M_T's attributes for this diagnosis only), (b) the same
   states as a generator's output reaches the discriminator (its dtype under autocast) and (c) as
   a bf16 sigmoid gave them; and, as the floor, (d) one half of M_S from the other. Chance (patch
   accuracy 0.5) is the right answer for (a) and (b); above it, the discriminator sees a
   difference between M_S and M_T that no G_T can remove (expert against random play);
3. Q_S's gap between its best and second-best action on M_S, beside the resolution of a bf16 Q
   value of that size.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ktrl.cli import run_stage, stage_parser
from ktrl.config import Params
from ktrl.cyclegan import LossSettings, discriminator_loss, generator_terms, make_models, sample_batch
from ktrl.formats.base import StateFormat
from ktrl.formats.registry import load_env_model, load_qnetwork, state_format
from ktrl.memory import read_memory
from ktrl.params import load_params
from ktrl.play import Transitions
from ktrl.q_views import PreciseQ
from ktrl.runtime import bf16_autocast, seed_everything
from ktrl.start_search import search_start
from ktrl.unit_range import to_unit


def term_gradients(params: Params, fmt: StateFormat, q_net: nn.Module, env_model: nn.Module,
                   mem_s: Transitions, mem_t: Transitions, batches: int,
                   rng: np.random.Generator) -> dict[str, float]:
    """Gradient norm on G_T's weights of each weighted term (weight times term), at a fresh start,
    averaged over `batches` batches; 'q_bf16_head' is L_Q with Q_S's head left in bf16."""
    cfg = params.correspondence
    device = torch.device("cpu")
    loss = LossSettings.of(params)
    models = make_models(cfg, device, fmt, mem_t.obs.shape[1:])
    q = PreciseQ(q_net)
    search_start(models, fmt, sample_batch(mem_s, mem_t, cfg.search_batch, rng, device), q, env_model,
                 loss, cfg.angle_candidates, rng)
    params_g = [p for p in models.g_t.parameters()]
    sums: dict[str, float] = {}
    for _ in range(batches):
        batch = sample_batch(mem_s, mem_t, cfg.batch_size, rng, device)
        for name, net in (("", q), ("_bf16_head", PreciseQ(q_net, fp32_head=False))):
            with bf16_autocast(device, cfg.bf16):
                terms, _ = generator_terms(models, batch, net, env_model, loss)
            keys = list(terms) if name == "" else ["q"]
            for k in keys:
                if not terms[k].requires_grad:  # a term left out at weight 0 (L_F)
                    sums[k + name] = 0.0
                    continue
                grads = torch.autograd.grad(loss.weights[k] * terms[k].float(), params_g, retain_graph=True,
                                            allow_unused=True)
                norm = math.sqrt(sum(float(g.float().square().sum()) for g in grads if g is not None))
                sums[k + name] = sums.get(k + name, 0.0) + norm / batches
    return sums


@dataclass(frozen=True)
class Separation:
    """A discriminator's held-out result: LSGAN loss and the share of patches on the right side."""

    loss: float
    accuracy: float


def discriminator_separation(make_d: Callable[[], nn.Module], real: torch.Tensor, fake: torch.Tensor,
                             steps: int, batch_size: int, lr: float, betas: tuple[float, float],
                             rng: np.random.Generator, bf16: bool) -> Separation:
    """Train a fresh discriminator `steps` steps on the first half of `real` against the first half
    of `fake` (LSGAN, as the learner), then score it on the second halves: patch accuracy 0.5 is
    chance."""
    d = make_d()
    opt = torch.optim.Adam(d.parameters(), lr, betas=betas)
    half_r, half_f = len(real) // 2, len(fake) // 2
    for _ in range(steps):
        i, j = rng.integers(0, half_r, batch_size), rng.integers(0, half_f, batch_size)
        with bf16_autocast(real.device, bf16):
            loss = discriminator_loss(d, real[i], fake[j]).float()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    d.eval()
    with torch.no_grad(), bf16_autocast(real.device, bf16):
        out_r = torch.cat([d(real[k:k + 64]).float() for k in range(half_r, len(real), 64)])
        out_f = torch.cat([d(fake[k:k + 64]).float() for k in range(half_f, len(fake), 64)])
    loss = 0.5 * (float((out_r - 1).square().mean()) + float(out_f.square().mean()))
    right = (float((out_r > 0.5).float().mean()) * out_r.numel() + float((out_f <= 0.5).float().mean())
             * out_f.numel()) / (out_r.numel() + out_f.numel())
    return Separation(round(loss, 4), round(right, 4))


def output_dtype(g: nn.Module, x: torch.Tensor, bf16: bool) -> torch.dtype:
    """The dtype a generator's output has under the learner's autocast."""
    with torch.no_grad(), bf16_autocast(x.device, bf16):
        return g(x[:2]).dtype


def q_gaps(q_net: nn.Module, obs: np.ndarray) -> dict[str, float]:
    """Best minus second-best Q_S on states `obs`, against the spacing of bf16 numbers at the best
    Q value's size (2^(floor(log2 |q|) - 7)): half a spacing is the smallest error a bf16 head keeps."""
    q = PreciseQ(q_net)
    with torch.no_grad():
        values = torch.cat([q(torch.from_numpy(obs[k:k + 256])) for k in range(0, len(obs), 256)])
    top = values.topk(2, 1).values
    gap = (top[:, 0] - top[:, 1]).numpy()
    ulp = np.exp2(np.floor(np.log2(np.maximum(top[:, 0].abs().numpy(), 1e-30))) - 7)
    return {"states": float(len(obs)), "median_gap": float(np.median(gap)),
            "p10_gap": float(np.percentile(gap, 10)), "median_bf16_step": float(np.median(ulp)),
            "share_gap_below_half_step": float(np.mean(gap < ulp / 2)),
            "median_abs_q": float(np.median(top[:, 0].abs().numpy()))}


def main(argv: list[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--q-source", default="models/q_source.pt")
    parser.add_argument("--env-model", default="models/env_model.pt")
    parser.add_argument("--source-memory", default="data/memories/source.zarr")
    parser.add_argument("--target-memory", default="data/memories/target.zarr")
    parser.add_argument("--disc-steps", type=int, default=300)
    parser.add_argument("--batches", type=int, default=4)
    parser.add_argument("--states", type=int, default=2000, help="states of each memory used in part 2")
    args = parser.parse_args(argv)
    params = load_params(args.params)
    fmt = state_format(params.env)
    rng = seed_everything(params.seed).numpy
    q_net, _ = load_qnetwork(args.q_source, "cpu")
    q_net.requires_grad_(False)
    env_model = fmt.fp32_output(load_env_model(args.env_model, "cpu").requires_grad_(False))
    mem_s, _ = read_memory(args.source_memory, expect={"role": "source", "state_format": fmt.name})
    mem_t, attrs_t = read_memory(args.target_memory, expect={"role": "target", "state_format": fmt.name})
    fmt.undo_target(mem_t.obs[:1], attrs_t["transform"])  # refused before any work where none is exact
    c = params.correspondence
    print(f"generator {c.generator} {c.filters}x{c.blocks}, downsampling {c.downsampling}, framewise "
          f"{c.framewise}, bf16 {c.bf16}; lambdas cyc {params.lambda_cyc}, q {params.lambda_q}, m "
          f"{params.lambda_m}, f {c.feature_weight}; target {attrs_t['transform']}")

    print(f"1. gradient norm on G_T of each weighted term (mean of {args.batches} batches of {c.batch_size})")
    grads = term_gradients(params, fmt, q_net, env_model, mem_s, mem_t, args.batches, rng)
    for k, v in grads.items():
        print(f"   {k:12s} {v:.4g}")

    n = min(args.states, len(mem_s.action) // 2, len(mem_t.action))
    order = rng.permutation(len(mem_s.action))
    real, other = (to_unit(torch.from_numpy(mem_s.obs[np.sort(order[k * n:(k + 1) * n])])) for k in (0, 1))
    undone = fmt.undo_target(mem_t.obs[rng.permutation(len(mem_t.action))[:n]], attrs_t["transform"])
    perfect = to_unit(torch.from_numpy(undone))
    dtype = output_dtype(make_models(c, torch.device("cpu"), fmt, perfect.shape[1:]).g_t, perfect, c.bf16)

    def make_d() -> nn.Module:
        return fmt.discriminator(c, tuple(perfect.shape[1:]))

    print(f"2. a fresh discriminator, {args.disc_steps} steps, held out: LSGAN loss, patch accuracy "
          f"(chance 0.5; lsgan loss 0.25)")
    b_name = f"(b) the same as a generator gives it ({str(dtype).removeprefix('torch.')})"
    cases = [("(a) M_T undone by the true inverse (a perfect G_T)", perfect),
             (b_name, perfect.to(dtype)),
             ("(c) the same rounded to bf16 (a bf16 sigmoid's output)", perfect.bfloat16()),
             ("(d) other states of M_S", other)]
    for k, (name, fake) in enumerate(cases):
        if k > 0 and fake.dtype == perfect.dtype and torch.equal(fake, perfect):
            print(f"   {name:58s} the same states as (a)", flush=True)
            continue
        sep = discriminator_separation(make_d, real, fake, args.disc_steps, c.batch_size, c.lr,
                                       (c.beta1, c.beta2), rng, c.bf16)
        print(f"   {name:58s} loss {sep.loss:.4f}  accuracy {sep.accuracy:.3f}", flush=True)

    gaps = q_gaps(q_net, mem_s.obs[: min(len(mem_s.action), 5000)])
    print("3. Q_S on M_S: best minus second-best action, against a bf16 Q value's resolution")
    print(f"   median |Q| {gaps['median_abs_q']:.4g}; median gap {gaps['median_gap']:.4g}, 10th percentile "
          f"{gaps['p10_gap']:.4g}; bf16 step at |Q| {gaps['median_bf16_step']:.4g}; "
          f"share of states whose gap is below half a step {gaps['share_gap_below_half_step']:.3f}")


if __name__ == "__main__":
    run_stage(main)
